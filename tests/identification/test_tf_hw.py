"""Transfer function (minimum phase) and Hammerstein-Wiener known-truth tests."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.signal

from engine_core.identification import (
    HammersteinWienerModel,
    TransferFunctionModel,
    fit_percent,
    identify,
    model_from_dict,
)
from tests.identification.id_records import chirp, prbs

DT = 1e-3


def _record(num: list[float], den: list[float], seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    u = chirp(20.0, DT, 0.1, 10.0)
    y0 = scipy.signal.lti(num, den).output(u, np.arange(u.size) * DT)[1]
    return u, y0 + 0.01 * np.std(y0) * rng.standard_normal(u.size)  # 1 % noise


# 3 poles (-5, -6 +/- 13.7j rad/s), 1 zero at -10 rad/s, DC gain 2.
DEN = list(np.polymul([1.0, 5.0], [1.0, 12.0, 225.0]))
MP_NUM = [225.0, 2250.0]


def test_tf_recovers_minimum_phase_truth() -> None:
    u, y = _record(MP_NUM, DEN, 31)
    model = identify("tf", u=u, y=y, dt_s=DT, decimate_to_hz=200.0)  # the TF fit is scored at 200 Hz (see below)
    assert isinstance(model, TransferFunctionModel)
    assert model.is_minimum_phase and not model.report.warnings
    true_poles = np.sort_complex(np.roots(DEN))
    # Tolerance 10 % of |p| per pole: chirp data (little excitation below 1 Hz), 1 % noise,
    # ZOH model of a smooth input at 200 Hz (measured error 6 % on the real pole).
    err = np.abs(np.sort_complex(model.poles) - true_poles) / np.abs(true_poles)
    assert np.all(err < 0.10)
    assert model.dc_gain == pytest.approx(2.0, rel=0.02)  # 2 %
    assert model.zeros[0].real == pytest.approx(-10.0, rel=0.15)  # 15 % (measured 13 %: weakly excited)
    tf_c = model.to_control()
    assert tf_c.dt == 0  # continuous
    clone = model_from_dict(json.loads(json.dumps(model.to_dict())))
    assert np.array_equal(clone.simulate(u[::5]), model.simulate(u[::5]))


@pytest.mark.parametrize("enforce", [True, False])
def test_tf_flags_non_minimum_phase_truth(enforce: bool) -> None:
    u, y = _record([-225.0, 2250.0], DEN, 32)  # zero at +10 rad/s
    model = identify("tf", u=u, y=y, dt_s=DT, decimate_to_hz=200.0, enforce_minimum_phase=enforce)
    assert any("non-minimum phase" in w for w in model.report.warnings)
    assert model.is_minimum_phase is enforce
    if enforce:
        assert any("reflected" in w for w in model.report.warnings)


def _deadzone_saturation(u: np.ndarray) -> np.ndarray:
    """Dead zone |u| < 0.2, unit slope, saturation at +/-0.6."""
    return np.clip(np.sign(u) * np.maximum(np.abs(u) - 0.2, 0.0), -0.6, 0.6)


def _output_map(w: np.ndarray) -> np.ndarray:
    """Piecewise linear: slope 1 below 0.3, slope 0.3 above."""
    return np.where(w < 0.3, w, 0.3 + 0.3 * (w - 0.3))


def _hw_truth(u: np.ndarray) -> np.ndarray:
    # 2 poles at 0.8 +/- 0.2j, 2 zeros, unit DC gain, one sample delay.
    f = np.real(np.poly([0.8 + 0.2j, 0.8 - 0.2j]))
    b = np.array([0.0, 0.5, -0.2, 0.1])
    b = b * np.sum(f) / np.sum(b)
    return _output_map(scipy.signal.lfilter(b, f, _deadzone_saturation(u)))


def test_hw_recovers_block_structure() -> None:
    rng = np.random.default_rng(41)
    u = np.repeat(rng.uniform(-1.0, 1.0, 800), 8)
    y0 = _hw_truth(u)
    y = y0 + 0.005 * rng.standard_normal(u.size)  # about 2 % of the output std
    # Held-out record: a fresh run from rest, so the free run starts from the same state.
    u_val = np.repeat(np.random.default_rng(42).uniform(-1.0, 1.0, 200), 8)
    model = identify("hw", u=u, y=y, dt_s=0.01, decimate_to_hz=None, u_val=u_val, y_val=_hw_truth(u_val), nb=3, nf=2, nk=1)
    assert isinstance(model, HammersteinWienerModel)
    # MATLAB's nlhw orders: nb = 3 B coefficients (two zeros, the paper's model) after nk = 1
    assert np.count_nonzero(model.b) == 3 and model.b[0] == 0.0
    assert model.report.fit_percent_validation >= 95.0  # type: ignore[operator]  # brief: >= 95 %
    # Unit-DC-gain linear block; poles near the truth (5 %, piecewise approximation).
    err = np.abs(np.sort_complex(model.poles) - np.sort_complex([0.8 - 0.2j, 0.8 + 0.2j]))
    assert np.all(err < 0.05 * 0.82)
    clone = model_from_dict(json.loads(json.dumps(model.to_dict())))
    assert np.array_equal(clone.simulate(u), model.simulate(u))
    stepper = model.make_stepper()
    stepped = np.array([stepper.step(float(v)) for v in u[:200]])
    np.testing.assert_allclose(stepped, model.simulate(u[:200]), rtol=0, atol=1e-9)  # rounding only


def test_tf_stepper_matches_simulate() -> None:
    rng = np.random.default_rng(5)
    u = prbs(3000, 20, rng)
    y = scipy.signal.lti(MP_NUM, DEN).output(u, np.arange(u.size) * 0.005)[1]
    model = identify("tf", u=u, y=y, dt_s=0.005, decimate_to_hz=None)
    stepper = model.make_stepper()
    stepped = np.array([stepper.step(float(v)) for v in u[:300]])
    np.testing.assert_allclose(stepped, model.simulate(u[:300]), rtol=0, atol=1e-9)
    assert fit_percent(y, model.predict(u, y, 1)) >= fit_percent(y, model.simulate(u)) - 1e-6
