"""Input delay ``nk`` of the SS, NARX, HW and TF estimators: known dead-time truth."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.signal

from engine_core.errors import ConfigError
from engine_core.identification import fit_percent, identify, model_from_dict
from engine_core.identification._oe import estimate_delay

DT = 0.01
DELAY = 4  # samples


def _plant(u: np.ndarray, delay: int) -> np.ndarray:
    """2nd-order lag (poles 0.9 and 0.7, unit DC gain) with taps q^-delay .. q^-(delay+2)."""
    b = np.concatenate([np.zeros(delay), [0.01, 0.015, 0.005]])
    return np.asarray(scipy.signal.lfilter(b, np.poly([0.9, 0.7]), u))


@pytest.fixture(scope="module")
def record() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(5)
    u = np.repeat(rng.uniform(-1.0, 1.0, 300), 8)
    u_val = np.repeat(rng.uniform(-1.0, 1.0, 100), 8)
    y = _plant(u, DELAY) + 0.005 * rng.standard_normal(u.size)
    return u, y, u_val, _plant(u_val, DELAY)


def test_estimate_delay_finds_the_dead_time(record: tuple[np.ndarray, ...]) -> None:
    u, y, _, _ = record
    assert estimate_delay(u, y, DT) == DELAY
    assert estimate_delay(u, _plant(u, 0), DT) == 0


@pytest.mark.parametrize("method", ["ss", "narx", "hw", "tf"])
def test_auto_delay_fits_and_round_trips(record: tuple[np.ndarray, ...], method: str) -> None:
    u, y, u_val, y_val = record
    model = identify(method, u=u, y=y, dt_s=DT, decimate_to_hz=None, u_val=u_val, y_val=y_val, nk="auto")
    assert model.report.input_delay == DELAY
    assert model.report.fit_percent_validation is not None and model.report.fit_percent_validation > 97.0
    clone = model_from_dict(json.loads(json.dumps(model.to_dict())))
    assert np.array_equal(clone.simulate(u_val), model.simulate(u_val))
    stepper = model.make_stepper()
    stepped = np.array([stepper.step(float(v)) for v in u_val[:120]])
    np.testing.assert_allclose(stepped, model.simulate(u_val[:120]), rtol=0, atol=1e-9)
    # Dead time: the response to an input starting at t = 0 is zero before the delay.
    rest = model.simulate(np.zeros(DELAY))  # a static map may have a small offset at 0
    assert np.all(np.abs(model.simulate(np.ones(DELAY)) - rest) < 1e-9)


def test_delay_beats_no_delay_and_default_is_paper_form(record: tuple[np.ndarray, ...]) -> None:
    u, y, u_val, y_val = record
    plain = identify("ss", u=u, y=y, dt_s=DT, decimate_to_hz=None)
    assert plain.report.input_delay == 0  # paper Eq. (19): no delay unless asked
    delayed = identify("ss", u=u, y=y, dt_s=DT, decimate_to_hz=None, nk=DELAY)
    assert fit_percent(y_val, delayed.simulate(u_val)) > fit_percent(y_val, plain.simulate(u_val)) + 2.0
    assert delayed.to_control().nstates == 2 + DELAY
    assert delayed.order == 2 and delayed.zeros.size <= 2  # the delay adds no finite zero
    assert np.sum(np.abs(delayed.poles) < 1e-9) == DELAY


def test_tf_delay_is_explicit(record: tuple[np.ndarray, ...]) -> None:
    u, y, _, _ = record
    model = identify("tf", u=u, y=y, dt_s=DT, decimate_to_hz=None, nk=DELAY)
    assert model.delay_s == pytest.approx((DELAY) * DT)  # type: ignore[attr-defined]
    assert model.is_minimum_phase
    assert model.to_control().dt == 0  # rational part, continuous


@pytest.mark.parametrize("bad", [-1, 1.5, "x", True])
def test_bad_delay_rejected(record: tuple[np.ndarray, ...], bad: object) -> None:
    u, y, _, _ = record
    with pytest.raises(ConfigError, match="nk"):
        identify("ss", u=u, y=y, dt_s=DT, decimate_to_hz=None, nk=bad)
