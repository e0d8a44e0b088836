"""Known truth at 200 000 samples (1 kHz, native rate): the long-record code paths recover it.

At this length the delay search uses its spectral fits, the output-error refinements the
normal-equation steps, and NARX its blocked normal equations; the oracles are the true
poles (each estimator's own linear part) and the noise ceiling of the fit (the true
system's output scored against the noisy measurement).  Tolerances are stated per test.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from engine_core.identification import fit_percent, identify

N = 200_000
DT = 1e-3
DELAY = 6  # samples of dead time before the first tap
TRUE_POLES = (0.99, 0.95)  # tau ~ 99.5 ms and 19.5 ms at 1 kHz
NOISE = 0.01  # output noise, fraction of the output's std


def _plant(s: np.ndarray) -> np.ndarray:
    """Unit-DC-gain 2nd-order lag with taps at DELAY .. DELAY + 1 (b0 = b1)."""
    a = np.poly(TRUE_POLES)
    g = float(np.sum(a))
    b = np.concatenate([np.zeros(DELAY), [g / 2, g / 2]])
    return np.asarray(scipy.signal.lfilter(b, a, s))


@pytest.fixture(scope="module")
def steps() -> np.ndarray:
    return np.repeat(np.random.default_rng(21).uniform(-1.0, 1.0, N // 20), 20)  # 50 Hz switching: the delay shows


def _noisy(y_true: np.ndarray, seed: int) -> np.ndarray:
    return y_true + NOISE * float(np.std(y_true)) * np.random.default_rng(seed).standard_normal(y_true.size)


def _z_poles(poles: np.ndarray) -> list[float]:
    return sorted(float(np.real(p)) for p in poles if abs(p) > 1e-3)


@pytest.mark.parametrize("method", ["ss", "tf"])
def test_linear_methods_recover_poles_delay_and_fit_ceiling(steps: np.ndarray, method: str) -> None:
    """SS and TF with the true delay: poles within 0.3 %, fit within 0.1 points of the ceiling."""
    y_true = _plant(steps)
    y = _noisy(y_true, 3)
    options = {"order": 2} if method == "ss" else {"n_poles": 2, "n_zeros": 1}
    model = identify(method, u=steps, y=y, dt_s=DT, nk=DELAY, **options)  # type: ignore[arg-type]
    assert model.report.n_samples == N and model.report.rate_change is None
    poles = model.poles if method == "ss" else np.exp(np.asarray(model.poles) * DT)  # TF: s-plane -> z
    np.testing.assert_allclose(_z_poles(poles), sorted(TRUE_POLES), rtol=3e-3)
    assert model.report.fit_percent > fit_percent(y, y_true) - 0.1


def test_hammerstein_wiener_recovers_the_linear_block_and_fit_ceiling(steps: np.ndarray) -> None:
    """Input dead zone and output saturation around the plant: poles within 1 %, fit within
    1 point of the ceiling (10 uniform breakpoints approximate the kinks, which fall between them)."""
    u = 2.0 * steps
    dead = np.sign(u) * np.maximum(np.abs(u) - 0.3, 0.0)
    y_true = np.clip(_plant(dead), -1.2, 1.2)
    y = _noisy(y_true, 4)
    model = identify("hw", u=u, y=y, dt_s=DT, nb=2, nf=2, nk=DELAY)
    np.testing.assert_allclose(_z_poles(model.poles), sorted(TRUE_POLES), rtol=1e-2)
    assert model.report.fit_percent > fit_percent(y, y_true) - 1.0


def test_narx_reaches_the_fit_ceiling_of_the_linear_plant(steps: np.ndarray) -> None:
    """The plant itself (no nonlinearity), units chosen on held-out data: within 0.2 points of
    the noise ceiling, and the held-out choice is reported."""
    y_true = _plant(steps)
    y = _noisy(y_true, 5)
    model = identify("narx", u=steps, y=y, dt_s=DT, na=2, nb=1, nk=DELAY)
    assert model.report.fit_percent > fit_percent(y, y_true) - 0.2
    assert any(w.startswith("units chosen on the held-out last quarter") for w in model.report.warnings)
