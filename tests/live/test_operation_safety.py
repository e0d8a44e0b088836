"""Operation you can trust (issue 10): clamp episodes clear, the unload interlock, no
nuisance underspeed trip in the coast-down, a reset waits for the tail, skipped steps are listed."""

from __future__ import annotations

import numpy as np
import pytest

from engine_core.config import LiveConfig, SequenceStep
from engine_core.live import CoastDownPendingError, InterlockError, LiveSession, UnloadInterlock
from engine_core.live.sequence import SequenceRunner
from engine_core.live.summaries import LiveSummary
from engine_core.plant import layout as L

DT = 1e-3


def clamp_session(chunks: list[int]) -> LiveSession:
    """25 deg at 2000 rpm in speed control: the dyno clamps at its current and voltage limits, then 5 deg again."""
    s = LiveSession.start(LiveConfig(max_duration_s=60.0, test_limits=[]))  # no dyno trip: the clamp episodes only
    s.advance(200)
    s.command(throttle_deg=25.0)
    for n in chunks:
        s.advance(n)
    s.command(throttle_deg=5.0)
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


def test_a_clamp_still_on_at_the_end_of_the_record_stays_active() -> None:
    s = LiveSession.start(LiveConfig(max_duration_s=60.0, test_limits=[]))
    s.advance(200)
    s.command(throttle_deg=25.0)
    s.advance(3000)  # still clamped at the current limit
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
