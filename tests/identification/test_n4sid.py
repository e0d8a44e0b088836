"""N4SID + refinement: pole recovery on PRBS and on the paper's chirp (Eq. 18)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.signal

from engine_core.errors import DataError
from engine_core.identification import StateSpaceModel, fit_percent, identify, model_from_dict
from tests.identification.id_records import chirp, prbs

TRUE_POLES = np.array([0.9 + 0.2j, 0.9 - 0.2j])


def _pole_error(est: np.ndarray, true: np.ndarray) -> float:
    """Largest relative distance between sorted pole sets."""
    est = np.sort_complex(est)
    true = np.sort_complex(true)
    return float(np.max(np.abs(est - true) / np.abs(true)))


@pytest.fixture(scope="module")
def prbs_record() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(11)
    u = prbs(4000, 5, rng)
    y0 = scipy.signal.lfilter([0.0, 0.5, 0.3], np.real(np.poly(TRUE_POLES)), u)
    y = y0 + 0.05 * rng.standard_normal(u.size)  # noise about 3 % of the output std
    return u, y, y0


@pytest.fixture(scope="module")
def chirp_record() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """0.1 -> 10 Hz over 20 s at 1 kHz through a 3 Hz, zeta 0.3 resonance."""
    rng = np.random.default_rng(12)
    dt = 1e-3
    u = chirp(20.0, dt, 0.1, 10.0)
    wn, zeta = 2 * np.pi * 3.0, 0.3
    sys_c = scipy.signal.lti([wn**2], [1.0, 2 * zeta * wn, wn**2])
    y = sys_c.output(u, np.arange(u.size) * dt)[1] + 0.05 * rng.standard_normal(u.size)
    z_true = np.exp(np.roots([1.0, 2 * zeta * wn, wn**2]) * 0.005)  # at the 200 Hz model rate
    return u, y, z_true


def test_prbs_poles_within_1_percent(prbs_record: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    u, y, y0 = prbs_record
    model = identify("ss", u=u, y=y, dt_s=0.01, decimate_to_hz=None, order=2)
    assert isinstance(model, StateSpaceModel)
    assert _pole_error(model.poles, TRUE_POLES) < 0.01  # 1 % (brief)
    assert model.report.converged
    assert fit_percent(y0, model.simulate(u)) > 99.0  # noise-free truth, 1 % slack
    assert model.report.singular_values is not None and model.report.order == 2


def test_default_keeps_the_rate(chirp_record: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    """No silent decimation: without decimate_to_hz the model runs at the record's rate."""
    u, y, _ = chirp_record
    model = identify("ss", u=u[:6000], y=y[:6000], dt_s=1e-3, order=2, refine=False)
    assert model.dt_s == 1e-3 and model.report.rate_change is None


def test_automatic_order_is_two(prbs_record: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    u, y, _ = prbs_record
    model = identify("ss", u=u, y=y, dt_s=0.01, decimate_to_hz=None, order=None)
    assert model.report.order == 2


def test_chirp_poles_and_subspace_is_worse(chirp_record: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    u, y, z_true = chirp_record
    refined = identify("ss", u=u, y=y, dt_s=1e-3, order=2, decimate_to_hz=200.0)
    subspace = identify("ss", u=u, y=y, dt_s=1e-3, order=2, refine=False, decimate_to_hz=200.0)
    assert refined.dt_s == pytest.approx(0.005)  # decimation to 200 Hz, asked for
    assert refined.report.rate_change is not None and "1000 Hz to 200 Hz" in refined.report.rate_change
    assert _pole_error(refined.poles, z_true) < 0.01  # 1 % (brief)
    # Pure subspace on a chirp: worse poles and a worse simulation fit.
    assert _pole_error(subspace.poles, z_true) > _pole_error(refined.poles, z_true)
    assert subspace.report.fit_percent < refined.report.fit_percent - 5.0  # at least 5 points


def test_round_trip_stepper_predict(prbs_record: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    u, y, _ = prbs_record
    model = identify("ss", u=u, y=y, dt_s=0.01, decimate_to_hz=None).with_offsets(10.0, 50.0)
    clone = model_from_dict(json.loads(json.dumps(model.to_dict())))
    assert np.array_equal(clone.simulate(u), model.simulate(u))  # bit-identical
    assert clone.report == model.report
    stepper = model.make_stepper()
    stepped = np.array([stepper.step(float(v)) for v in u[:300]])
    np.testing.assert_allclose(stepped, model.simulate(u[:300]), rtol=0, atol=1e-9)  # rounding only
    np.testing.assert_allclose(model.simulate_absolute(u + 10.0), model.simulate(u) + 50.0, atol=1e-9)
    one_step = fit_percent(y, model.predict(u, y, 1))
    assert one_step >= fit_percent(y, model.simulate(u)) - 1e-9
    assert model.is_minimum_phase in (True, False)
    assert model.to_control().dt == pytest.approx(0.01)


def test_order_above_hankel_rank(prbs_record: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    u, y, _ = prbs_record
    with pytest.raises(DataError, match="Hankel rank"):
        identify("ss", u=u, y=y, dt_s=0.01, decimate_to_hz=None, order=12, horizon=10)
