"""Nonlinear ARX: known nonlinear truth, direct term, stepper, predictor, guard."""

from __future__ import annotations

import json

import numpy as np
import pytest

from engine_core.identification import NarxModel, fit_percent, identify, model_from_dict


def _truth(u: np.ndarray) -> np.ndarray:
    """y(t) = 0.7 y(t-1) - 0.2 y(t-2) + 0.6 u(t-1) + 0.3 tanh(2 u(t)) + 0.2 u(t-1)^2."""
    y = np.zeros(u.size)
    for t in range(2, u.size):
        y[t] = 0.7 * y[t - 1] - 0.2 * y[t - 2] + 0.6 * u[t - 1] + 0.3 * np.tanh(2 * u[t]) + 0.2 * u[t - 1] ** 2
    return y


@pytest.fixture(scope="module")
def record() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First 4000 samples: estimation; last 2000: a separate noise-free run from rest."""
    rng = np.random.default_rng(21)
    u_est = np.repeat(rng.uniform(-1.0, 1.0, 400), 10)
    u_val = np.repeat(rng.uniform(-1.0, 1.0, 200), 10)
    y_est = _truth(u_est) + 0.01 * rng.standard_normal(u_est.size)  # noise about 2 % of std
    return np.concatenate([u_est, u_val]), np.concatenate([y_est, _truth(u_val)]), np.concatenate([_truth(u_est), _truth(u_val)])


@pytest.mark.parametrize("nonlinearity", ["wavelet", "sigmoid"])
def test_heldout_fit_above_95(record: tuple[np.ndarray, np.ndarray, np.ndarray], nonlinearity: str) -> None:
    u, y, y0 = record
    model = identify(
        "narx", u=u[:4000], y=y[:4000], dt_s=0.01, decimate_to_hz=None, u_val=u[4000:], y_val=y0[4000:], nonlinearity=nonlinearity
    )
    assert isinstance(model, NarxModel)
    assert model.report.fit_percent_validation is not None
    assert model.report.fit_percent_validation >= 95.0  # brief: >= 95 % on held-out data
    assert not model.report.diverged


def test_linear_is_worse_than_wavelet(record: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    u, y, y0 = record
    lin = identify(
        "narx", u=u[:4000], y=y[:4000], dt_s=0.01, decimate_to_hz=None, u_val=u[4000:], y_val=y0[4000:], nonlinearity="linear"
    )
    wav = identify(
        "narx", u=u[:4000], y=y[:4000], dt_s=0.01, decimate_to_hz=None, u_val=u[4000:], y_val=y0[4000:], nonlinearity="wavelet"
    )
    assert wav.report.fit_percent_validation > lin.report.fit_percent_validation  # type: ignore[operator]


def test_direct_term_stepper_roundtrip_predict(record: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    u, y, _ = record
    model = identify("narx", u=u[:4000], y=y[:4000], dt_s=0.01, decimate_to_hz=None, n_units=8)
    # Direct term: changing u(k) changes y(k) immediately.
    base = model.simulate(np.zeros(5))
    kicked = model.simulate(np.array([0.0, 0.0, 0.0, 0.0, 1.0]))
    assert abs(kicked[4] - base[4]) > 0.1
    clone = model_from_dict(json.loads(json.dumps(model.to_dict())))
    assert np.array_equal(clone.simulate(u), model.simulate(u))  # bit-identical
    stepper = model.make_stepper()
    stepped = np.array([stepper.step(float(v)) for v in u[:200]])
    np.testing.assert_allclose(stepped, model.simulate(u[:200]), rtol=0, atol=1e-9)  # rounding only
    assert fit_percent(y, model.predict(u, y, 1)) > fit_percent(y, model.simulate(u))
    assert fit_percent(y, model.predict(u, y, 5)) > fit_percent(y, model.simulate(u)) - 1.0  # 1 point


def test_guard_bounds_divergence(record: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    u, y, _ = record
    model = identify("narx", u=u[:2000], y=y[:2000], dt_s=0.01, decimate_to_hz=None, nonlinearity="linear")
    unstable = model.__class__(**{**model.__dict__, "lin": np.array([3.0, 0.0, 0.0, 0.0, 0.0])})
    out, diverged = unstable.simulate_status(u[:500])
    assert diverged and np.all(np.isfinite(out))
    assert np.all(out <= model.y_bounds[1]) and np.all(out >= model.y_bounds[0])
