"""The interactive tuner's numerics on a known plant (closed forms: integral action, the static
throttle a load needs) and its robustness knob."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from engine_core.config import parse_run_config
from engine_core.control.pid import PIDGains
from engine_core.control.tuner import tune_point
from engine_core.errors import ConfigError
from engine_core.identification.metrics import FitReport
from engine_core.identification.n4sid import StateSpaceModel

GAIN_NM_PER_DEG = 13.0


@pytest.fixture(scope="module")
def model() -> StateSpaceModel:
    """13 Nm/deg through a 50 ms lag and 40 ms of input delay at 100 Hz (the 5 deg point's shape)."""
    sys = ct.ss(ct.sample_system(ct.tf([GAIN_NM_PER_DEG], [0.05, 1.0]), 0.01))
    return StateSpaceModel(
        dt_s=0.01,
        a=np.asarray(sys.A),
        b=np.asarray(sys.B),
        c=np.asarray(sys.C),
        d=np.asarray(sys.D),
        x0=np.zeros(1),
        input_delay=4,
        report=FitReport(fit_percent=97.0),
    )


def test_tuning_meets_the_target_and_integral_action_closes_both_responses(model: StateSpaceModel) -> None:
    res = tune_point(model, ms_target=1.5, load_step_nm=10.0)
    assert res.report.stable and 1.45 <= res.report.ms <= 1.5 * 1.001
    assert res.reference_speed_rpm[-1] == pytest.approx(1.0, abs=0.03)  # no steady error after a reference step
    assert res.load_speed_rpm[-1] == pytest.approx(0.0, abs=0.05 * abs(min(res.load_speed_rpm)))
    # steady state: the engine carries the load (the shaft's B w -> 0), so the throttle is T_load / gain
    assert res.load_throttle_deg[-1] == pytest.approx(10.0 / GAIN_NM_PER_DEG, rel=0.03)
    assert len(res.frequency_hz) == len(res.loop_magnitude_db) == len(res.loop_phase_deg)


def test_a_higher_ms_target_gives_a_faster_less_robust_loop(model: StateSpaceModel) -> None:
    slow, fast = tune_point(model, ms_target=1.3), tune_point(model, ms_target=2.0)
    assert fast.report.crossover_rad_s > slow.report.crossover_rad_s
    assert fast.gains.ki_deg_per_rpm_s > slow.gains.ki_deg_per_rpm_s
    assert min(fast.load_speed_rpm) > min(slow.load_speed_rpm)  # a smaller dip under the same load step
    assert fast.report.phase_margin_deg < slow.report.phase_margin_deg


def test_hand_set_gains_are_analysed_as_given(model: StateSpaceModel) -> None:
    g = PIDGains(0.004, 0.02, 0.0004, 0.01)
    res = tune_point(model, gains=g)
    assert res.gains == g and res.ms_target is None and res.report.ms > 1.0


def test_saved_gains_must_name_a_scheduling_point() -> None:
    cfg = parse_run_config({"kind": "cruise", "gains": [{"throttle_deg": 5, "kp_deg_per_rpm": 0.005, "ki_deg_per_rpm_s": 0.03}]})
    assert cfg.gains[0].throttle_deg == 5.0  # type: ignore[union-attr]
    with pytest.raises(ConfigError) as exc:
        parse_run_config({"kind": "cruise", "gains": [{"throttle_deg": 7, "kp_deg_per_rpm": 0.005, "ki_deg_per_rpm_s": 0.03}]})
    assert exc.value.field == "gains.0.throttle_deg" and "not a scheduling point" in exc.value.message


def test_an_unstable_loop_has_no_finite_ms(model: StateSpaceModel) -> None:
    """Found in review: hand-set gains that destabilise the loop were shown with Ms 1.55 (the peak of |S| on the
    grid), and a cruise run on them oscillated at 630 rpm peak to peak.  An unstable loop's Ms is unbounded:
    infinite in Python, null in JSON."""
    res = tune_point(model, gains=PIDGains(0.02, 0.2, 0.0, 0.01))
    assert not res.report.stable and res.report.ms == float("inf")
    assert res.report.to_dict()["ms"] is None
    # the oracle: a closed-loop pole outside the unit circle
    assert max(abs(p) for p in res.report.closed_loop_poles) > 1.0


def test_the_tuner_refuses_a_model_that_fails_the_quality_gate(model: StateSpaceModel) -> None:
    """Found in review: the tuner tuned a model with a held-out fit of -35 % and a pole at z = 1 (a cruise run
    on it is refused), and showed a stable loop at the target Ms."""
    from dataclasses import replace

    from engine_core.control.tuner import tune_stored_model
    from engine_core.errors import ModelQualityError

    poor = replace(model, report=FitReport(fit_percent=97.0, fit_percent_validation=-35.0))
    with pytest.raises(ModelQualityError) as exc:
        tune_stored_model(poor.to_dict(), ms_target=1.5, speed_rpm=1500.0, source="stored model m1")
    assert exc.value.field == "model_id"
    assert "held-out fit -35.0 % is below the 60 % floor" in str(exc.value) and "stored model m1" in str(exc.value)
    assert "at 1500 rpm" in str(exc.value)
    assert tune_stored_model(model.to_dict(), ms_target=1.5).report.stable  # a good model still tunes


def test_the_response_window_follows_a_slow_tuning_until_it_settles(model: StateSpaceModel) -> None:
    """Found in review: a fixed 3 s window cut a robust (Ms 1.1) tuning's load response while it still recovered.
    Oracle: the shown load response ends inside the 2 % settling band of its own peak, and a fast tuning keeps 3 s."""
    slow = tune_point(model, ms_target=1.1)
    peak = max(abs(v) for v in slow.load_speed_rpm)
    assert slow.time_s[-1] > 3.0
    assert abs(slow.load_speed_rpm[-1]) <= 0.02 * peak and abs(slow.reference_speed_rpm[-1] - 1.0) <= 0.02
    assert tune_point(model, ms_target=2.0).time_s[-1] == pytest.approx(3.0, abs=0.02)
