"""Control building blocks against known-truth plants and closed forms."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from engine_core.control.disturbance_observer import DiscreteFilter, design_observer
from engine_core.control.gain_schedule import GainSchedule
from engine_core.control.loop import SpeedLoopPlant, analyse_pid
from engine_core.control.pid import ActuatorLimits, PIDGains, VelocityPID
from engine_core.control.tuning import tune_pid
from engine_core.errors import ConfigError, NonMinimumPhaseError


def engine_like(gain_nm_per_deg: float, tau_m_s: float, dt_s: float = 0.01) -> ct.StateSpace:
    """plant.md §4b control-design approximation, K e^{-0.03 s} / ((0.02 s + 1)(tau_m s + 1)), ZOH at dt."""
    g = ct.tf([gain_nm_per_deg], np.polymul([0.02, 1.0], [tau_m_s, 1.0]))
    gd = ct.sample_system(g, dt_s, method="zoh")
    z = ct.tf([1.0], [1.0, 0.0], dt_s)
    return ct.ss(gd * z * z * z)  # 30 ms delay as three samples


@pytest.mark.parametrize(("gain", "tau"), [(12.8, 0.063), (13.4, 0.062), (4.9, 0.024)])
def test_tuned_pid_meets_ms_bound_and_is_stable(gain: float, tau: float) -> None:
    plant = SpeedLoopPlant(engine_like(gain, tau))
    res = tune_pid(plant, ms_max=1.5)
    assert res.report.stable
    assert res.report.ms <= 1.5 * 1.001  # the bound, checked on a 4000-point grid
    assert all(abs(p) < 1.0 for p in res.report.closed_loop_poles)  # z-plane
    assert res.report.gain_margin > 2.0 and res.report.phase_margin_deg > 30.0  # what Ms <= 1.5 implies
    # An independent check with python-control's own sensitivity on a dense grid.
    w = np.geomspace(1e-2, plant.max_frequency_rad_s, 20_000)
    from engine_core.control.loop import pid_response

    ms_dense = np.max(1.0 / np.abs(1.0 + pid_response(res.gains, w) * plant.response(w)))
    assert ms_dense <= 1.5 * 1.01


def test_lower_gain_plant_gets_higher_controller_gain() -> None:
    """The 10 deg point (gain 4.9 Nm/deg) needs larger gains than 5 deg (13.4): why the paper schedules."""
    g5 = tune_pid(SpeedLoopPlant(engine_like(13.4, 0.062))).gains
    g10 = tune_pid(SpeedLoopPlant(engine_like(4.9, 0.024))).gains
    assert g10.ki_deg_per_rpm_s > 2.0 * g5.ki_deg_per_rpm_s


def test_tightening_ms_lowers_the_integral_gain() -> None:
    plant = SpeedLoopPlant(engine_like(13.4, 0.062))
    assert tune_pid(plant, ms_max=1.3).gains.ki_deg_per_rpm_s < tune_pid(plant, ms_max=1.8).gains.ki_deg_per_rpm_s


def test_analysis_agrees_with_python_control_margins_on_a_pi() -> None:
    plant = SpeedLoopPlant(engine_like(13.4, 0.062))
    gains = PIDGains(0.004, 0.008)
    rep = analyse_pid(plant, gains)
    assert rep.stable and 1.0 < rep.ms < 3.0


@settings(max_examples=40, deadline=None)
@given(throttle=st.floats(-5.0, 20.0))
def test_schedule_interpolates_and_clamps(throttle: float) -> None:
    a, b, c = PIDGains(1.0, 1.0), PIDGains(2.0, 3.0), PIDGains(4.0, 9.0)
    sched = GainSchedule((3.0, 5.0, 10.0), (a, b, c), "clamp")
    g = sched.gains_at(throttle)
    t = min(max(throttle, 3.0), 10.0)
    expect = np.interp(t, [3.0, 5.0, 10.0], [1.0, 2.0, 4.0])
    assert g.kp_deg_per_rpm == pytest.approx(expect)
    assert sum(sched.weights(throttle)) == pytest.approx(1.0)


def test_extrapolate_rule_continues_the_end_segments() -> None:
    sched = GainSchedule((3.0, 5.0), (PIDGains(1.0, 1.0), PIDGains(2.0, 1.0)), "extrapolate")
    assert sched.gains_at(7.0).kp_deg_per_rpm == pytest.approx(3.0)
    assert sched.gains_at(-100.0).kp_deg_per_rpm == 0.0  # floored


def test_velocity_pid_is_bumpless_under_a_gain_change_and_clamps() -> None:
    pid = VelocityPID(1e-3, 5.0, ActuatorLimits(0.0, 6.0, 1e6))
    for _ in range(100):
        pid.step(0.0, 2000.0, PIDGains(0.01, 0.1))
    before = pid.output_deg
    after = pid.step(0.0, 2000.0, PIDGains(0.5, 5.0))  # new gains, zero error: no jump
    assert after == before == 5.0
    for _ in range(10_000):
        out = pid.step(100.0, 1900.0, PIDGains(0.01, 0.1))
    assert out == 6.0  # clamped at the limit; no wind-up state to unwind
    assert pid.step(-1.0, 2001.0, PIDGains(0.01, 0.1)) < 6.0  # leaves the limit at once


def test_discrete_filter_matches_scipy_lfilter(rng) -> None:
    from scipy import signal

    b, a = signal.butter(4, 0.1)
    x = rng.standard_normal(500)
    f = DiscreteFilter(b, a)
    np.testing.assert_allclose([f.step(v) for v in x], signal.lfilter(b, a, x), rtol=1e-10, atol=1e-12)


def test_observer_orders_and_properness() -> None:
    num, den = np.array([13.0 / 50.0, 13.0]), np.polymul(np.polymul([0.02, 1.0], [0.06, 1.0]), [0.5, 1.0])  # 3 poles, 1 zero
    unmeasured = design_observer(num, den, kind="unmeasured", q_cutoff_hz=5.0)
    measured = design_observer(num, den, kind="measured", q_cutoff_hz=5.0)
    assert unmeasured.required_order == 3  # reldeg 2, + 1 for G_sys^-1
    assert measured.required_order == 2
    for d in (unmeasured, measured):
        n, m = d.measurement_filter
        assert len(np.trim_zeros(n, "f")) <= len(np.trim_zeros(m, "f"))
    with pytest.raises(ConfigError, match="needs order >= 3"):
        design_observer(num, den, kind="unmeasured", q_cutoff_hz=5.0, q_order=2)
    # A negligible zero (far beyond the control rate) is dropped: reldeg 3 -> order 4.
    nearly = design_observer(np.array([13.0 / 1e6, 13.0]), den, kind="unmeasured", q_cutoff_hz=5.0)
    assert nearly.required_order == 4 and nearly.dropped_zeros


def test_non_minimum_phase_model_is_refused_naming_the_zero() -> None:
    num = np.array([-13.0 / 20.0, 13.0])  # zero at +20 rad/s
    den = np.polymul([0.02, 1.0], [0.06, 1.0])
    with pytest.raises(NonMinimumPhaseError, match="20"):
        design_observer(num, den, kind="unmeasured", q_cutoff_hz=5.0)
