"""Operation you can trust (issue 10): clamp episodes clear, the unload interlock, no
nuisance underspeed trip in the coast-down, a reset waits for the tail, skipped steps are listed,
the throttle of n/α within what the dyno absorbs, an e-stop in the alarm list, no alarm left
active that cannot apply in the safe state."""

from __future__ import annotations

import numpy as np
import pytest

from engine_core.config import LiveConfig, SequenceStep
from engine_core.errors import ConfigError
from engine_core.live import CoastDownPendingError, InterlockError, LiveSession, UnloadInterlock, replay
from engine_core.live.sequence import SequenceRunner
from engine_core.live.summaries import LiveSummary
from engine_core.plant import layout as L
from engine_core.plant.bench import engine_steady_state
from engine_core.units import RPM_PER_RAD_S

DT = 1e-3


def clamp_session(chunks: list[int]) -> LiveSession:
    """A speed step 2000 -> 3000 rpm: the dyno clamps at its current and voltage limits while it accelerates, then 6 deg."""
    s = LiveSession.start(LiveConfig(max_duration_s=60.0, test_limits=[]))  # no dyno trip: the clamp episodes only
    s.advance(200)
    s.command(setpoint_rpm=3000.0)
    for n in chunks:
        s.advance(n)
    s.command(throttle_deg=6.0)
    for n in chunks:
        s.advance(n)
    return s


@pytest.mark.parametrize("chunks", [[3000], [37, 411, 1, 999, 1552]])
def test_a_clamp_episode_gets_its_clear_time_when_the_clamp_ends(chunks: list[int]) -> None:
    s = clamp_session(chunks)
    rows = s.rows()
    flags = rows[:, L.O_FLAGS].astype(np.int64)
    clamps = {a.limit: a for a in s.alarms if a.level == "clamp"}
    assert set(clamps) == {"current_clamp", "voltage_clamp"}
    for kind, bit in (("current_clamp", L.FLAG_CURRENT_CLAMP), ("voltage_clamp", L.FLAG_VOLTAGE_CLAMP)):
        on = np.flatnonzero(flags & bit)
        # oracle: the first sample without the flag after the episode's last one with it (exact to 1e-9 s)
        assert clamps[kind].cleared_time_s == pytest.approx(rows[on[-1] + 1, L.O_TIME], abs=1e-9)
        assert clamps[kind].time_s == pytest.approx(rows[on[0], L.O_TIME], abs=1e-9)
    cleared = [e for e in s.events if e["kind"] == "alarm_cleared"]
    assert sorted(e["limit"] for e in cleared) == ["current_clamp", "voltage_clamp"]


def test_a_voltage_clamp_records_the_voltage_the_controller_demanded() -> None:
    s = clamp_session([3000])
    rows = s.rows()
    (clamp,) = [a for a in s.alarms if a.limit == "voltage_clamp"]
    k = int(np.flatnonzero(rows[:, L.O_FLAGS].astype(np.int64) & L.FLAG_VOLTAGE_CLAMP)[0])
    # oracle: the kernel's speed PI (paper Eq. 5-6), V = Ke w_meas + P e + I (integral + e dt), with the integral
    # recovered from the sample before the step, where nothing clamped and the demand was the terminal voltage
    p = s.bench.params
    ke, kp, ki = p.dyno.back_emf_constant_v_per_rad_s, p.controller.proportional_v_per_rad_s, p.controller.integral_v_per_rad
    w0, e0 = rows[k - 1, L.O_SPEED_MEAS] / RPM_PER_RAD_S, rows[k - 1, L.O_SPEED_ERR] / RPM_PER_RAD_S
    integral = (rows[k - 1, L.O_VOLTAGE] - ke * w0 - kp * e0) / ki
    w, e = rows[k, L.O_SPEED_MEAS] / RPM_PER_RAD_S, rows[k, L.O_SPEED_ERR] / RPM_PER_RAD_S
    demand_v = ke * w + kp * e + ki * (integral + e * DT)
    assert (clamp.channel, clamp.unit, clamp.limit_value, clamp.time_s) == ("dyno_voltage_demand_v", "V", 96.0, rows[k, L.O_TIME])
    assert clamp.value == pytest.approx(demand_v, rel=1e-9) and clamp.value > 120.0  # not the 96 V the bus allowed
    assert rows[k, L.O_VOLTAGE] <= 96.0


def test_a_clamp_still_on_at_the_end_of_the_record_stays_active() -> None:
    s = LiveSession.start(LiveConfig(max_duration_s=60.0, test_limits=[]))
    s.advance(200)
    s.command(setpoint_rpm=3600.0)  # a 1600 rpm step: the dyno motors at its current clamp while it accelerates
    s.advance(60)  # the record ends 60 ms into the step, still clamped
    assert int(s.rows()[-1, L.O_FLAGS]) & L.FLAG_CURRENT_CLAMP
    (current,) = [a for a in s.alarms if a.limit == "current_clamp"]
    assert current.cleared_time_s is None


def test_estop_at_2000_rpm_coasts_to_standstill_without_an_underspeed_trip() -> None:
    # the default test limits include underspeed 600/400 rpm, 0.5 s delay, reaction safe_state
    s = LiveSession.start(LiveConfig(max_duration_s=60.0, safe_state={"tail_s": 10.0}))
    s.advance(1000)
    assert s.rows()[-1, L.O_SPEED] == pytest.approx(2000.0, abs=5.0)
    s.emergency_stop(by="bob")
    while not s.tail_done:
        assert len(s.advance(700))
    tail = s.rows()[1000:]
    assert tail[-1, L.O_SPEED] < 1.0  # standstill within the 10 s tail
    assert np.count_nonzero(tail[:, L.O_SPEED_MEAS] < 400.0) > 5000  # far below the trip level for seconds
    assert [a for a in s.alarms if a.limit == "underspeed"] == []
    assert [t.to_state for t in s.transitions] == ["running", "e_stopped", "safe"]  # no second trip
    # after the reset the bench is at standstill: the underspeed limit arms only once the speed has
    # reached its warning level (600 rpm), then a drop below it warns and trips after its 0.5 s delay
    s.reset(by="bob", acknowledge=True)
    s.advance(2000)
    assert [a for a in s.alarms if a.limit == "underspeed"] == []  # 2 s at standstill: no stall alarm
    s.command(setpoint_rpm=2000.0, throttle_deg=5.0)
    s.advance(3000)
    assert s.rows()[-1, L.O_SPEED] > 600.0 and [a for a in s.alarms if a.limit == "underspeed"] == []
    s.command(setpoint_rpm=300.0, throttle_deg=0.0)
    s.advance(4000)
    fired = [(a.limit, a.level) for a in s.alarms if a.limit == "underspeed"]
    assert fired[:2] == [("underspeed", "warning"), ("underspeed", "trip")], fired


def test_a_reset_waits_for_the_coast_down_tail() -> None:
    s = LiveSession.start(LiveConfig(max_duration_s=60.0, safe_state={"tail_s": 2.0}))
    s.advance(500)
    s.emergency_stop()
    s.advance(500)
    with pytest.raises(CoastDownPendingError, match=r"1\.5 s of 2 s remain") as info:
        s.reset(acknowledge=True)
    assert info.value.remaining_s == pytest.approx(1.5, abs=DT / 2)
    assert s.state == "safe" and s.tail_remaining_s == pytest.approx(1.5, abs=DT / 2)
    s.advance(1499)
    with pytest.raises(CoastDownPendingError, match=r"0\.0 s of 2 s remain"):
        s.reset(acknowledge=True)  # one sample short
    s.advance(1)
    assert s.tail_done and s.tail_remaining_s == 0.0
    s.reset(acknowledge=True)
    assert s.state == "running" and [e["action"] for e in s.log] == ["estop", "reset"]


def loaded_session(**interlock: float) -> LiveSession:
    s = LiveSession.start(LiveConfig(max_duration_s=60.0))
    if interlock:
        s.interlock = UnloadInterlock(**interlock)
    s.advance(200)
    s.command(throttle_deg=12.0)  # the dyno holds 2000 rpm and absorbs the engine's torque
    s.advance(1500)
    return s


def test_switching_the_dyno_off_under_load_needs_confirm() -> None:
    s = loaded_session()
    absorbed = float(s.rows()[-1, L.O_T_DYNO])
    assert absorbed > 40.0
    with pytest.raises(InterlockError, match=r"dyno off unloads the engine at 20\d\d rpm") as info:
        s.command(dyno_mode="off")
    assert "above 10 Nm or 3000 rpm" in info.value.condition and "confirm" in str(info.value)
    assert s.demand.dyno_mode == "speed" and s.log[-1]["args"] == {"throttle_deg": 12.0}  # refused: nothing changed
    with pytest.raises(InterlockError, match="dyno torque control at 0 Nm drops the load"):
        s.command(dyno_mode="torque", load_torque_nm=0.0)
    s.command(dyno_mode="torque", load_torque_nm=30.0)  # still loaded: no interlock
    s.command(dyno_mode="speed", setpoint_rpm=2000.0)
    s.command(dyno_mode="off", confirm=True, by="alice")
    assert s.demand.dyno_mode == "off"
    assert any(e["kind"] == "interlock_override" and e["by"] == "alice" for e in s.events)


def test_the_interlock_lets_an_unloaded_slow_bench_go_off() -> None:
    s = LiveSession.start(LiveConfig(max_duration_s=60.0, initial={"throttle_deg": 2.5}))
    s.advance(500)
    assert abs(float(s.rows()[-1, L.O_T_DYNO])) < 10.0
    s.command(dyno_mode="off")  # below 10 Nm and 3000 rpm: nothing to run away
    assert s.demand.dyno_mode == "off"


def test_the_interlock_thresholds_are_the_sessions() -> None:
    s = loaded_session(torque_nm=200.0, speed_rpm=5000.0)
    s.command(dyno_mode="off")  # the rig set the interlock above this load
    assert s.demand.dyno_mode == "off"


def test_skipped_steps_are_listed_with_index_label_time_and_who() -> None:
    steps = [
        SequenceStep(label="idle", setpoint_rpm=2000.0, throttle_deg=5.0, dwell_s=1.0, record_s=0.5),
        SequenceStep(label="mid", setpoint_rpm=2500.0, throttle_deg=10.0, dwell_s=5.0, record_s=0.5),
        SequenceStep(label="high", setpoint_rpm=3000.0, throttle_deg=12.0, dwell_s=1.0, record_s=0.5),
    ]
    s = LiveSession.start(LiveConfig(max_duration_s=60.0, sequence=steps))
    runner = SequenceRunner(s, steps)
    runner.advance(1500)  # into step 2's dwell
    runner.skip(by="alice")
    runner.advance(10_000)
    assert runner.state == "completed" and runner.reason == "2 of 3 steps completed, 1 skipped"
    assert [(k.step, k.label, k.by) for k in runner.skipped] == [(2, "mid", "alice")]
    assert runner.skipped[0].time_s == pytest.approx(1.5, abs=DT / 2)
    assert [p.step for p in runner.points] == [1, 3]  # no stationary point of the skipped step
    summary = LiveSummary(
        n_samples=len(s.rows()),
        duration_s=s.time_s,
        alarms=s.alarms,
        transitions=s.transitions,
        action_log=s.log,
        end_state=s.state,
        skipped_steps=runner.skipped,
    ).model_dump()
    assert summary["skipped_steps"] == [{"step": 2, "label": "mid", "time_s": pytest.approx(1.5), "by": "alice"}]


def at_1000_rpm(throttle_deg: float) -> LiveSession:
    """A session held at 1000 rpm in dyno speed control (n/α) with the default test limits (dyno_current 400/449 A, 1 s)."""
    return LiveSession.start(
        LiveConfig(
            max_duration_s=60.0, initial={"speed_rpm": 1000.0, "throttle_deg": throttle_deg}, dyno={"setpoint_rpm": 1000.0}
        )
    )


def test_the_throttle_offered_at_1000_rpm_held_does_not_trip_the_dyno_current() -> None:
    premise = at_1000_rpm(8.0)  # what the issue saw: 8 deg at 1000 rpm is more than the dyno absorbs
    premise.advance(3000)
    assert premise.state == "safe" and "dyno_current trip" in premise.safe_detail
    s = at_1000_rpm(3.0)
    s.advance(200)
    lo, hi = s.allowed_ranges()["throttle_deg"]
    assert lo == 0.0 and 5.0 < hi < 8.0, hi
    s.command(throttle_deg=hi)
    s.advance(10_000)  # held 10 s: ten times the trip's delay
    assert s.state == "running", s.safe_detail
    assert [a.limit for a in s.alarms if a.level in ("trip", "clamp")] == []
    held = s.rows()[-5000:]
    assert np.abs(held[:, L.O_CURRENT]).max() < 449.0  # oracle: the dyno_current trip level, never reached
    assert held[-1, L.O_THR_CMD] == hi and held[-1, L.O_SPEED] == pytest.approx(1000.0, abs=5.0)
    with pytest.raises(ConfigError, match=rf"outside the allowed range 0\.00 to {hi:.2f} at 1000 rpm") as info:
        s.command(throttle_deg=hi + 0.2)
    assert info.value.field == "throttle_deg"
    assert s.demand.throttle_deg == hi  # refused: nothing changed
    # a command that also moves the setpoint is bounded at the new speed, where the throttle is then held
    s.command(throttle_deg=12.0, setpoint_rpm=2000.0)
    with pytest.raises(ConfigError, match="at 1000 rpm"):
        s.command(throttle_deg=8.0, setpoint_rpm=1000.0)
    # in T/α and off/α the dyno does not hold the speed: the plate's travel is the range
    s.command(dyno_mode="torque", load_torque_nm=60.0)
    assert s.allowed_ranges()["throttle_deg"] == (0.0, 74.0)


def test_a_setpoint_alone_must_leave_the_held_throttle_within_what_the_dyno_absorbs_there() -> None:
    s = LiveSession.start(LiveConfig(max_duration_s=60.0))
    s.advance(200)
    s.command(throttle_deg=9.0)  # within what the dyno absorbs at 2000 rpm, but 112 Nm at 1000 rpm is above 94.5 Nm
    lo, hi = s.allowed_ranges()["setpoint_rpm"]
    # oracle: at the band's low end the held throttle's steady torque less friction is what the dyno may absorb
    # (98 % of the 449 A trip x Kt = 92.4 Nm), within the 1 rpm rounding (about 0.1 Nm per rpm there)
    p = s.bench.params
    absorb_nm = p.dyno.torque_constant_nm_per_a * 0.98 * 449.0
    tables = s.bench.tables
    held = engine_steady_state(p, tables, 9.0, lo).engine_torque_nm - p.shaft.friction_nms_per_rad * lo / RPM_PER_RAD_S
    assert held == pytest.approx(absorb_nm, abs=0.2)
    assert 1000.0 < lo < 2000.0 < hi <= 6000.0
    with pytest.raises(ConfigError, match=rf"allowed range {lo:.1f} to {hi:.1f} with the throttle held at 9\.00 deg") as info:
        s.command(setpoint_rpm=1000.0)
    assert info.value.field == "setpoint_rpm" and s.demand.setpoint_rpm == 2000.0  # refused: nothing changed
    s.command(setpoint_rpm=1000.0, throttle_deg=5.0)  # the throttle moved in the same command: bounded at 1000 rpm
    s.command(setpoint_rpm=lo + 10.0, throttle_deg=9.0)
    s.advance(5000)  # held at the band's edge for 5 s (after the step's transient): no clamp, no trip
    held = s.rows()[-3000:]
    assert s.state == "running" and not np.any(held[:, L.O_FLAGS].astype(int) & (L.FLAG_CURRENT_CLAMP | L.FLAG_VOLTAGE_CLAMP))
    assert np.abs(held[:, L.O_CURRENT]).max() < 449.0 and held[-1, L.O_SPEED] == pytest.approx(lo + 10.0, abs=5.0)


def test_above_the_back_emf_limit_the_throttle_has_a_floor_below_which_the_dyno_voltage_leaves_its_bound() -> None:
    """At 3900 rpm the dyno's back-emf (97.6 V) is above what its armature may carry in steady state (98 % of the
    95.9 V dyno_voltage trip, 94.0 V): it cannot motor, and it brakes at least (97.6 - 94.0) V / 16.95 mOhm = 213 A,
    45 Nm.  A throttle whose torque less friction is below that pushes the armature voltage towards the trip."""
    at_3900 = {"initial": {"speed_rpm": 3900.0, "throttle_deg": 18.0}, "dyno": {"setpoint_rpm": 3900.0}}
    s = LiveSession.start(LiveConfig(max_duration_s=60.0, **at_3900))
    s.advance(200)
    lo, hi = s.allowed_ranges()["throttle_deg"]
    p = s.bench.params
    voltage_v = 0.98 * 95.9
    least_nm = 0.21 * (0.239 * 3900.0 / RPM_PER_RAD_S - voltage_v) / 0.01695  # oracle: the minimum brake above
    held = (
        engine_steady_state(p, s.bench.tables, lo, 3900.0).engine_torque_nm
        - p.shaft.friction_nms_per_rad * 3900.0 / RPM_PER_RAD_S
    )
    assert held == pytest.approx(least_nm, abs=0.2) and 10.0 < lo < 18.0 < hi
    with pytest.raises(ConfigError, match=rf"allowed range {lo:.2f} to {hi:.2f} at 3900 rpm") as info:
        s.command(throttle_deg=0.0)
    assert info.value.field == "throttle_deg"
    s.command(throttle_deg=lo + 0.5)
    s.advance(3000)
    held_rows = s.rows()[-1000:]
    assert s.state == "running" and held_rows[-1, L.O_SPEED] == pytest.approx(3900.0, abs=5.0)
    assert held_rows[:, L.O_VOLTAGE].mean() < voltage_v  # within the bound, 2 V below the trip
    # oracle, the premise: started 2 deg below the floor the armature sits above the bound, within 1 V of the trip
    premise = {**at_3900, "initial": {"speed_rpm": 3900.0, "throttle_deg": lo - 2.0}}
    below = LiveSession.start(LiveConfig(max_duration_s=60.0, test_limits=[], **premise))
    rows = below.advance(3000)
    assert voltage_v < rows[-1000:, L.O_VOLTAGE].mean() < 95.9
    # with the throttle closed the speed set-point's band ends below where the back-emf reaches 94.0 V (3755 rpm)
    s.command(setpoint_rpm=3000.0, throttle_deg=0.0)
    assert 3000.0 < s.allowed_ranges()["setpoint_rpm"][1] < 3755.0
    # from about 4053 rpm the minimum brake is above the current the dyno may carry: no throttle holds
    with pytest.raises(ConfigError, match="no throttle lets the dyno hold 4100 rpm steady") as info:
        s.command(setpoint_rpm=4100.0, throttle_deg=20.0)
    assert info.value.field == "throttle_deg" and "below about 4053 rpm" in str(info.value)


def test_a_sequence_step_outside_the_allowed_range_aborts_the_sequence_and_keeps_the_demand() -> None:
    steps = [
        SequenceStep(label="idle", setpoint_rpm=2000.0, throttle_deg=5.0, dwell_s=0.5),
        SequenceStep(label="lugging", setpoint_rpm=1000.0, throttle_deg=20.0, dwell_s=5.0),
    ]
    s = LiveSession.start(LiveConfig(max_duration_s=60.0, sequence=steps))
    runner = SequenceRunner(s, steps)
    runner.advance(2000)
    assert runner.state == "aborted" and runner.reason.startswith("step 2 lugging refused: throttle_deg: 20.0 is outside")
    assert s.state == "running" and (s.demand.setpoint_rpm, s.demand.throttle_deg) == (2000.0, 5.0)


def test_an_emergency_stop_is_an_alarm_row_acknowledged_and_cleared_like_a_trip() -> None:
    s = LiveSession.start(LiveConfig(max_duration_s=60.0, safe_state={"tail_s": 1.0}))
    s.advance(500)
    s.emergency_stop(by="bob")
    (row,) = [a for a in s.alarms if a.limit == "emergency_stop"]
    assert (row.level, row.reaction, row.by, row.channel, row.unit) == ("trip", "e_stop", "bob", "speed_measured_rpm", "rpm")
    assert row.time_s == pytest.approx(0.5, abs=DT / 2) and row.limit_value is None
    assert row.value == pytest.approx(s.rows()[-1, L.O_SPEED_MEAS])  # the speed it was pressed at
    assert row.cleared_time_s is None and row.acknowledged_by is None
    s.advance(1000)
    assert [a.limit for a in s.acknowledge(by="carol", at="2026-12-25T05:00:00")] == ["emergency_stop"]
    assert (row.acknowledged_by, row.acknowledged_time_s, row.acknowledged_at) == ("carol", s.time_s, "2026-12-25T05:00:00")
    s.reset(by="carol", acknowledge=True)
    assert row.cleared_time_s == pytest.approx(s.transitions[-1].time_s)  # released by the reset
    again = replay(s.config, s.log, until_step=s.step)
    assert [(a.limit, a.by, a.time_s, a.cleared_time_s) for a in again.alarms] == [
        (a.limit, a.by, a.time_s, a.cleared_time_s) for a in s.alarms
    ]


def test_an_underspeed_alarm_that_cannot_apply_in_the_safe_state_clears_when_it_begins() -> None:
    s = LiveSession.start(LiveConfig(max_duration_s=60.0, safe_state={"tail_s": 2.0}))  # underspeed 600/400 rpm, 0.5 s
    s.advance(500)
    s.command(setpoint_rpm=500.0, throttle_deg=0.0)  # below the warning level, above the trip
    s.advance(3000)
    (warning,) = [a for a in s.alarms if a.limit == "underspeed"]
    assert warning.level == "warning" and warning.cleared_time_s is None
    s.emergency_stop()
    safe_from = s.time_s
    s.advance(3000)
    assert s.tail_done
    assert warning.cleared_time_s == pytest.approx(safe_from, abs=1e-9)  # oracle: the first sample of the safe state
    assert [a.limit for a in s.alarms if a.cleared_time_s is None] == ["emergency_stop"]


def test_the_load_offered_held_against_the_engine_does_not_trip_the_dyno_current() -> None:
    """Found in review: the offered load maximum was the clamp's 94.5 Nm (450 A), above the 449 A trip."""
    s = LiveSession.start(
        LiveConfig(max_duration_s=60.0, initial={"speed_rpm": 2000.0, "throttle_deg": 5.0}, dyno={"setpoint_rpm": 2000.0})
    )
    s.advance(200)
    s.command(throttle_deg=s.allowed_ranges()["throttle_deg"][1])  # the engine at what the dyno absorbs at 2000 rpm
    s.advance(3000)
    hi = s.allowed_ranges()["load_torque_nm"][1]
    kt = s.bench.params.dyno.torque_constant_nm_per_a
    assert hi == pytest.approx(kt * 0.98 * 449.0)  # oracle: 98 % of the dyno_current trip, below the 450 A clamp
    s.command(dyno_mode="torque", load_torque_nm=hi)  # T/α: the dyno holds the offered maximum against the engine
    s.advance(5000)  # five times the trip's delay
    assert s.state == "running", s.safe_detail
    held = s.rows()[-4000:]
    assert np.abs(held[:, L.O_CURRENT]).max() < 449.0  # the trip level, never reached
    with pytest.raises(ConfigError) as info:
        s.command(load_torque_nm=kt * 450.0)  # the clamp's torque is no longer offered
    assert info.value.field == "load_torque_nm"
