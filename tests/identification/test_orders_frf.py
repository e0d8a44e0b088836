"""Order conventions, order selection and the empirical FRF, against known truths."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from engine_core.errors import ConfigError
from engine_core.identification import identify
from engine_core.identification.frf import empirical_frf
from engine_core.identification.order_selection import information_criteria, select_order

DT = 0.01


def test_hw_nb_counts_coefficients_like_matlab() -> None:
    rng = np.random.default_rng(3)
    u = np.repeat(rng.uniform(-1, 1, 300), 8)
    y = np.asarray(scipy.signal.lfilter([0.0, 0.1, 0.05], np.poly([0.8, 0.5]), np.tanh(u)))
    for nb in (1, 2, 3):
        model = identify("hw", u=u, y=y, dt_s=DT, nb=nb, nf=2, nk=1, max_nfev=5)
        assert model.b.size == 1 + nb  # type: ignore[attr-defined]  # nk leading zero + nb coefficients
    with pytest.raises(ConfigError, match="nb"):
        identify("hw", u=u, y=y, dt_s=DT, nb=0, nf=2, nk=1)


def test_information_criteria_match_their_definitions() -> None:
    e = np.random.default_rng(0).standard_normal(1000) * 0.1
    aic, fpe = information_criteria(e, 5)
    v = np.mean(e**2)
    assert aic == pytest.approx(1000 * np.log(v) + 10)
    assert fpe == pytest.approx(v * (1 + 5 / 1000) / (1 - 5 / 1000))


def test_ss_order_selection_suggests_the_true_order() -> None:
    """Third-order truth (poles 0.95, 0.8, 0.5): order 3 reaches the best validation fit, 1 and 2 do not."""
    rng = np.random.default_rng(9)
    a = np.poly([0.95, 0.8, 0.5])
    u = np.repeat(rng.uniform(-1, 1, 500), 6)
    y = scipy.signal.lfilter([0.0, 0.05, -0.02, 0.01], a, u) + 0.001 * rng.standard_normal(u.size)
    u_est, y_est, y_val = u[:2000], y[:2000], y[2000:]

    def fit(n: int) -> tuple[np.ndarray, np.ndarray, int]:
        m = identify("ss", u=u_est, y=y_est, dt_s=DT, order=n, refine=False)
        # validation simulated through the estimation record, scored after it (known initial state)
        return y_est - m.predict(u_est, y_est, 1), m.simulate(u)[2000:], 3 * n + 1

    sel = select_order(range(1, 6), fit, y_val)
    assert sel.suggested_order == 3
    fits = {s.order: s.fit_percent_validation for s in sel.scores}
    assert fits[3] > 97.0 and fits[2] < fits[3] - 1.0


def test_empirical_frf_matches_the_true_response_where_coherent() -> None:
    rng = np.random.default_rng(4)
    b, a = [0.0, 0.2], [1.0, -0.8]
    u = rng.standard_normal(20_000)
    y = scipy.signal.lfilter(b, a, u) + 0.05 * rng.standard_normal(u.size)
    frf = empirical_frf(u, y, DT)
    f = np.array(frf.frequency_hz)
    _, h = scipy.signal.freqz(b, a, worN=2 * np.pi * f * DT)
    mag_true = 20 * np.log10(np.abs(h))
    good = np.array(frf.coherence) > 0.9
    assert good[: good.size // 3].mean() > 0.95  # white input: coherent where the low pass keeps the output above the noise
    # H1 relative standard error sqrt((1 - coh) / (2 n_d coh)) with n_d = 16 segments: below 1.8 %
    # (0.15 dB) where coh > 0.98; 1 dB is more than 6 standard errors
    tight = np.array(frf.coherence) > 0.98
    assert tight.sum() > 100
    assert np.max(np.abs(np.array(frf.magnitude_db)[tight] - mag_true[tight])) < 1.0
    assert frf.excited_band_hz[0] == pytest.approx(f[0]) and frf.excited_band_hz[1] == pytest.approx(f[-1])
    # a chirp that stops at 5 Hz: the excited band ends near there
    t = np.arange(20_000) * DT
    chirp = scipy.signal.chirp(t, 0.1, t[-1], 5.0)
    band = empirical_frf(chirp, scipy.signal.lfilter(b, a, chirp), DT).excited_band_hz
    assert 4.0 < band[1] < 7.0


def test_narx_picks_zero_units_for_a_linear_truth_and_ss_names_its_start() -> None:
    """A linear plant: held-out selection includes 0 units and must not need more than a few;
    the SS report says which refinement start won."""
    rng = np.random.default_rng(31)
    u = np.repeat(rng.uniform(-1, 1, 400), 8)
    y = scipy.signal.lfilter([0.0, 0.1, 0.05], np.poly([0.8, 0.5]), u) + 0.002 * rng.standard_normal(u.size)
    narx = identify("narx", u=u, y=y, dt_s=DT, nk=1)
    note = next(w for w in narx.report.warnings if w.startswith("units chosen on the held-out"))
    assert "0: " in note  # the linear model was a candidate
    scores = dict(part.split(": ") for part in note.split("quarter: ")[1].split(" -> ")[0].split(", "))
    best = max(float(v.rstrip(" %")) for v in scores.values())
    assert float(scores["0"].rstrip(" %")) > best - 0.5  # linear truth: 0 units is as good as any
    assert not any("worse on the estimation data" in w for w in narx.report.warnings)
    ss = identify("ss", u=u, y=y, dt_s=DT, order=2, nk=1)
    assert ss.report.refinement_start is not None and ss.report.refinement_start.split(" ")[0] in ("subspace", "arx")
