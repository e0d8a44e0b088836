"""Coefficient covariance: the reported standard deviations match the spread over noise realisations."""

from __future__ import annotations

import numpy as np
import scipy.signal

from engine_core.identification import identify
from engine_core.identification.uncertainty import confidence, estimate_uncertainty

DT = 0.01
B, A = [0.0, 0.1, 0.05], list(np.poly([0.8, 0.5]))


def _record(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    u = np.repeat(np.random.default_rng(0).uniform(-1, 1, 250), 6)  # the same input, fresh noise
    y0 = scipy.signal.lfilter(B, A, u)
    return u, y0 + 0.02 * rng.standard_normal(u.size), y0


def test_ss_coefficient_std_matches_monte_carlo_spread() -> None:
    """Oracle: 30 noise realisations; the predicted std of each coefficient within a factor 1.6 of the
    observed spread (the sample std of 30 draws is itself uncertain by about 13 %, and the
    covariance is asymptotic)."""
    estimates, predicted = [], []
    for seed in range(30):
        u, y, _ = _record(seed)
        model = identify("ss", u=u, y=y, dt_s=DT, order=2, nk=1)
        unc = estimate_uncertainty(model, u, y)
        assert unc is not None
        estimates.append(unc.values)
        predicted.append(unc.std)
    spread = np.std(np.array(estimates), axis=0, ddof=1)
    pred = np.mean(np.array(predicted), axis=0)
    big = spread > 1e-6  # coefficients fixed at zero by the delay have no spread
    ratio = pred[big] / spread[big]
    assert np.all((ratio > 1 / 1.6) & (ratio < 1.6)), ratio


def test_bode_band_covers_the_truth() -> None:
    """A pointwise 95 % band: over 12 noise realisations the truth lies inside it at about 95 % of
    (frequency, realisation) pairs; above 85 % is asked (12 correlated realisations, asymptotic covariance)."""
    f = np.geomspace(0.05, 45, 60)
    _, h = scipy.signal.freqz(B, A, worN=2 * np.pi * f * DT)
    true_db = 20 * np.log10(np.abs(h))
    inside = []
    for seed in range(100, 112):
        u, y, _ = _record(seed)
        model = identify("ss", u=u, y=y, dt_s=DT, order=2, nk=1)
        unc = estimate_uncertainty(model, u, y)
        assert unc is not None and 0.015 < unc.noise_std < 0.025  # the true 0.02
        band = confidence(model, unc, f)
        inside.append((np.array(band["magnitude_db_low"]) <= true_db) & (true_db <= np.array(band["magnitude_db_high"])))
    assert np.mean(inside) > 0.85
    assert len(band["pole_draws"]) == 200 * 2


def test_tf_has_coefficient_std() -> None:
    u, y, _ = _record(99)
    tf = identify("tf", u=u, y=y, dt_s=DT, n_poles=2, n_zeros=1, nk=1)
    unc_tf = estimate_uncertainty(tf, u, y)
    assert unc_tf is not None and unc_tf.names[0] == "num0" and all(s > 0 for s in unc_tf.std)
