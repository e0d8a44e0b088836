"""Analytic Jacobians of the nonlinear fits against finite differences, and their cost structure.

Oracle: central differences of the fit's own residual function at its start (step 1e-6
relative), so a wrong Jacobian column is caught whatever the optimiser then does.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import scipy.signal

from engine_core.identification import hammerstein_wiener, identify


def _record(n: int, delay: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Saturating Hammerstein-Wiener truth, 1 kHz, ``delay`` samples of dead time, 1 % noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    u = np.cos(2 * np.pi * (0.2 + 2.0 * t / t[-1]) * t)
    s = np.tanh(1.5 * u)
    w = scipy.signal.lfilter([0.0] * delay + [0.02, 0.015], [1.0, -1.6, 0.635], s)
    y = w + 0.2 * w**2
    return u, y + 0.01 * np.std(y) * rng.standard_normal(n)


def _fd_normal(resid: Callable[[np.ndarray], np.ndarray], theta: np.ndarray) -> np.ndarray:
    cols = []
    for i in range(theta.size):
        h = 1e-6 * max(1.0, abs(float(theta[i])))
        step = np.zeros(theta.size)
        step[i] = h
        cols.append((resid(theta + step) - resid(theta - step)) / (2.0 * h))
    return np.column_stack(cols)


def _check_lm_start(monkeypatch: pytest.MonkeyPatch, module: Any, checked: list[float]) -> None:
    """Wrap ``module.levenberg_marquardt``: compare ``normal`` with finite differences at the start."""
    real = module.levenberg_marquardt

    def wrapper(resid: Any, normal: Any, theta0: np.ndarray, **kw: Any) -> Any:
        r = resid(theta0)
        jtj, jtr = normal(theta0, r)
        jac = _fd_normal(resid, np.asarray(theta0, dtype=float))
        scale = np.sqrt(np.outer(np.diag(jac.T @ jac), np.diag(jac.T @ jac)))
        checked.append(float(np.max(np.abs(jtj - jac.T @ jac) / scale)))
        checked.append(float(np.max(np.abs(jtr - jac.T @ r)) / np.sqrt(np.max(np.diag(jac.T @ jac)) * float(r @ r))))
        return real(resid, normal, theta0, **kw)

    monkeypatch.setattr(module, "levenberg_marquardt", wrapper)


def test_hw_normal_equations_match_finite_differences(monkeypatch: pytest.MonkeyPatch) -> None:
    u, y = _record(4000, delay=3, seed=1)
    checked: list[float] = []
    _check_lm_start(monkeypatch, hammerstein_wiener, checked)
    identify("hw", u=u, y=y, dt_s=1e-3, nk=3, max_nfev=3)
    # Relative to the Gram diagonal: 1e-6 (central differences are good to ~1e-9 here; the
    # kinks of the piecewise-linear maps move a few samples across a breakpoint per step).
    assert checked and max(checked) < 1e-6


def test_hw_filters_skip_the_delay_taps(monkeypatch: pytest.MonkeyPatch) -> None:
    """No filter pass of a HW fit carries the dead time as zero taps (each one cost 3x more)."""
    u, y = _record(4000, delay=12, seed=2)
    real = scipy.signal.lfilter
    taps: list[int] = []

    def spy(b: Any, a: Any, x: Any, *args: Any, **kw: Any) -> Any:
        taps.append(int(np.size(b)))
        return real(b, a, x, *args, **kw)

    monkeypatch.setattr(scipy.signal, "lfilter", spy)
    model = identify("hw", u=u, y=y, dt_s=1e-3, nk=12, max_nfev=10)
    assert model.report.fit_percent > 95.0
    assert taps and max(taps) <= 3  # nb = 3 B coefficients, never 12 + 3


@pytest.mark.parametrize("nonlinearity", ["wavelet", "sigmoid"])
def test_narx_free_run_jacobian_matches_finite_differences(nonlinearity: str) -> None:
    import dataclasses

    from engine_core.identification import narx
    from engine_core.identification.base import freeze

    u, y = _record(3000, delay=2, seed=3)
    model = identify("narx", u=u, y=y, dt_s=1e-3, nk=2, n_units=4, nonlinearity=nonlinearity, max_nfev=2)
    p = model.lin.size
    theta = np.concatenate([model.lin, [model.bias], model.weights])

    def run(th: np.ndarray) -> np.ndarray:
        m = dataclasses.replace(model, lin=freeze(th[:p]), bias=float(th[p]), weights=freeze(th[p + 1 :]))
        return m.simulate(u)

    y_sim, diverged, jac = narx._free_run_jacobian(
        narx._KIND[model.nonlinearity], model.na, model.nb, model.nk, u, model.mu, model.sigma, model.lin,
        float(model.bias), model.centres, model.dilation, model.directions, model.weights,
        float(model.y_bounds[0]), float(model.y_bounds[1]),
    )  # fmt: skip
    assert not diverged
    np.testing.assert_allclose(y_sim, run(theta), rtol=0, atol=1e-12 * np.max(np.abs(y)))  # the same free run
    fd = _fd_normal(run, theta)
    # central differences (step 1e-6 relative) of a smooth map: 1e-6 of each column's largest entry
    np.testing.assert_allclose(jac, fd, rtol=0, atol=1e-6 * np.max(np.abs(fd)))


# 3 poles (-5, -6 +/- 13.7j rad/s), 1 zero at -10 rad/s, DC gain 2 (as in test_tf_hw).
_TF_DEN = list(np.polymul([1.0, 5.0], [1.0, 12.0, 225.0]))


def _tf_record(n: int, seed: int, num: list[float]) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    u = np.cos(2 * np.pi * (0.1 + 4.9 * t / t[-1]) * t)  # chirp 0.1 -> 10 Hz
    b, a, _ = scipy.signal.cont2discrete((num, _TF_DEN), 1e-3, method="zoh")
    y = scipy.signal.lfilter(np.ravel(b), a, u)
    return u, y + 0.01 * np.std(y) * rng.standard_normal(n)


def test_tf_jacobian_matches_finite_differences(monkeypatch: pytest.MonkeyPatch) -> None:
    from engine_core.identification import tf

    u, y = _tf_record(4000, 4, [-225.0, 2250.0])  # non-minimum phase: the free and the constrained fit run
    real = scipy.optimize.least_squares
    errors: list[float] = []

    def wrapper(fun: Any, x0: np.ndarray, *, jac: Any, **kw: Any) -> Any:
        x0 = np.asarray(x0, dtype=float)
        fd = _fd_normal(fun, x0)
        errors.append(float(np.max(np.abs(jac(x0) - fd)) / np.max(np.abs(fd))))
        return real(fun, x0, jac=jac, **kw)

    monkeypatch.setattr(tf.scipy.optimize, "least_squares", wrapper)
    identify("tf", u=u, y=y, dt_s=1e-3, max_nfev=5)
    # The chain's second factor is itself a forward difference of the coefficient map: 1e-5 of
    # the largest entry (measured ~1e-8).
    assert len(errors) == 2 and max(errors) < 1e-5


def test_tf_long_record_warm_start_matches_the_direct_fit(monkeypatch: pytest.MonkeyPatch) -> None:
    """The decimated warm start plus full-rate polish reaches the noise ceiling.

    The direct fit of this 1 kHz record stalls at 73 % (the N4SID start at 1 kHz is poor; the
    same 73.1 % with the finite-difference fit before the analytic Jacobian): the warm start is
    no worse than it, and reaches the ceiling that 1 % output noise sets (99.0 %).
    """
    from engine_core.identification import tf

    u, y = _tf_record(20_000, 5, [225.0, 2250.0])
    direct = identify("tf", u=u, y=y, dt_s=1e-3)
    monkeypatch.setattr(tf, "LONG_RECORD_SAMPLES", 10_000)
    monkeypatch.setattr(tf, "WARM_START_SAMPLES", 4_000)  # 5x decimated: 200 Hz, 4000 samples
    long = identify("tf", u=u, y=y, dt_s=1e-3)
    assert long.report.fit_percent >= direct.report.fit_percent
    assert long.report.fit_percent > 98.5  # ceiling 99.0 %, 0.5 point margin
    true_poles = np.sort_complex(np.roots(_TF_DEN))
    err = np.abs(np.sort_complex(long.poles) - true_poles) / np.abs(true_poles)
    assert np.all(err < 0.10)  # 10 % of |p|, the tolerance of test_tf_recovers_minimum_phase_truth
    assert long.dc_gain == pytest.approx(2.0, rel=0.02)
