"""Safe state after a trip or an e-stop is simulated and recorded (physics: fuel cut and a
closed throttle leave only friction and pumping, so the shaft decelerates), and a reset
returns to running; a session replays bit for bit from its action log."""

from __future__ import annotations

import numpy as np
import pytest

from engine_core.config import LiveConfig
from engine_core.live import LiveSession, replay
from engine_core.plant import layout as L
from engine_core.units import RPM_PER_RAD_S

DT = 1e-3


def run_to_overspeed(**cfg: object) -> tuple[LiveSession, int]:
    s = LiveSession.start(LiveConfig(max_duration_s=120.0, seed=5, noise={"speed_noise_rpm": 0.5}, **cfg))  # type: ignore[arg-type]
    s.advance(1000)
    s.command(dyno_mode="off", throttle_deg=40.0, confirm=True)  # nothing holds the engine: it runs up to the 6000 rpm trip
    while s.state == "running":
        s.advance(250)
    trip = next(t for t in s.transitions if t.to_state == "tripped")
    return s, round(trip.time_s / DT)


def test_trip_at_6000_rpm_records_a_falling_coast_down_with_fuel_cut_and_closed_throttle() -> None:
    s, k = run_to_overspeed()
    assert s.state == "safe" and s.safe_cause == "tripped" and "overspeed trip" in s.safe_detail
    while not s.tail_done:
        assert len(s.advance(700))
    rows = s.rows()
    tail = rows[k:]
    assert rows[k - 1, L.O_SPEED_MEAS] > 6000.0 >= rows[k - 2, L.O_SPEED_MEAS]  # tripped on the first sample above
    assert len(tail) == 10_000  # the default 10 s tail, sample for sample
    assert np.all(tail[:, L.O_THR_CMD] == 0.0)
    assert np.all(tail[:, L.O_FLAGS].astype(int) & L.FLAG_FUEL_CUT)
    assert tail[-1, L.O_THR] < 0.5  # the plate followed the command shut (20 ms lag)
    speed = tail[:, L.O_SPEED]
    assert speed[0] > 5900.0 and speed[-1] == pytest.approx(1000.0, abs=5.0)  # braked to the safe speed
    falling = speed[: int(np.argmax(speed < 1010.0))]
    assert np.all(np.diff(falling[50:]) < 0.0)  # monotonic once the fuel in flight has burnt
    # above 4140 rpm the dyno coasts with its armature off: there its back-emf less the 96 V bus would drive more
    # than its 450 A clamp through the armature (oracle: (96 V + 16.95 mOhm x 450 A) / 0.239 V s/rad); braking
    # from 6000 rpm drew 3 kA, 640 Nm.  Below that it brakes, at up to its current clamp, while the speed falls
    limit_rpm = (96.0 + 0.01695 * 450.0) / 0.239 * RPM_PER_RAD_S
    assert s.braking_limit_rpm() == pytest.approx(limit_rpm)
    switch = int(np.argmax(tail[:, L.O_MODE] == L.MODE_SPEED))
    assert np.all(tail[:switch, L.O_MODE] == L.MODE_OFF) and np.all(tail[switch:, L.O_MODE] == L.MODE_SPEED)
    assert tail[switch - 1, L.O_SPEED] < limit_rpm <= tail[switch - 2, L.O_SPEED]  # the sample after the first below it
    assert np.abs(tail[:, L.O_CURRENT]).max() <= 450.0 + 1.0  # within the clamp throughout (1 A: the clamp's own step)
    assert tail[switch : switch + 2000, L.O_T_DYNO].max() > 50.0
    assert any("below 4140 rpm the dyno brakes" in str(e["message"]) for e in s.events)
    # after the tail the bench holds: nothing new is simulated until a reset
    assert len(s.advance(500)) == 0 and s.state == "safe"
    s.reset(by="alice", acknowledge=True)
    assert all(a.acknowledged_by == "alice" for a in s.alarms)
    s.command(throttle_deg=5.0, setpoint_rpm=2000.0)
    after = s.advance(3000)
    assert s.state == "running" and len(after) == 3000
    assert not np.any(after[500:, L.O_FLAGS].astype(int) & L.FLAG_FUEL_CUT)  # fuel restored
    assert after[-1, L.O_SPEED] == pytest.approx(2000.0, abs=5.0) and after[-1, L.O_TORQUE] > 20.0


def test_a_dyno_trip_leaves_the_dyno_off() -> None:
    cfg = LiveConfig(
        max_duration_s=60.0, test_limits=[{"name": "dyno_current", "warning": 100.0, "trip": 150.0, "delay_s": 0.05}]
    )
    s = LiveSession.start(cfg)
    s.advance(200)
    s.command(setpoint_rpm=3000.0)  # a 1000 rpm step: the dyno motors at its 450 A clamp, far above 150 A, for 0.1 s
    s.advance(3000)
    assert s.state == "safe" and s.safe_dyno_off
    rows = s.rows()
    k = int(np.flatnonzero(rows[:, L.O_MODE] == L.MODE_OFF)[0])
    assert np.all(rows[k:, L.O_MODE] == L.MODE_OFF) and np.all(rows[k:, L.O_THR_CMD] == 0.0)


def test_an_emergency_stop_coasts_with_the_dyno_off_and_is_stored_as_such() -> None:
    s = LiveSession.start(LiveConfig(max_duration_s=60.0))
    s.advance(500)
    s.emergency_stop(by="bob")
    s.advance(3000)
    rows = s.rows()[500:]
    assert np.all(rows[:, L.O_MODE] == L.MODE_OFF) and np.all(rows[:, L.O_FLAGS].astype(int) & L.FLAG_FUEL_CUT)
    assert rows[-1, L.O_SPEED] < rows[0, L.O_SPEED] - 100.0
    s.stop("operator", by="bob")
    assert s.status == "e_stopped"


def test_replay_of_the_action_log_is_bit_for_bit() -> None:
    cfg = LiveConfig(
        max_duration_s=60.0,
        seed=9,
        noise={"speed_noise_rpm": 1.0, "flange_noise_nm": 0.5},
        ramps={"speed_rpm_per_s": 500.0, "torque_nm_per_s": 40.0, "throttle_deg_per_s": 10.0},
    )
    s = LiveSession.start(cfg)
    chunks = iter([37, 411, 50, 999, 3, 250, 1200, 77, 640, 128] * 3)
    plan = [
        lambda: s.command(throttle_deg=12.0),
        lambda: s.command(setpoint_rpm=2600.0),
        lambda: s.command(dyno_mode="torque", load_torque_nm=40.0),
        lambda: s.set_ramps(cfg.ramps.model_copy(update={"torque_nm_per_s": 5.0})),  # type: ignore[union-attr]
        lambda: s.command(load_torque_nm=70.0),
        lambda: s.command(throttle_deg=60.0, dyno_mode="off", confirm=True),
        None,
        None,
        lambda: (s.advance(round(s.tail_remaining_s / DT)), s.reset(acknowledge=True)),  # a reset waits for the tail
        lambda: s.command(throttle_deg=6.0, setpoint_rpm=1800.0),
    ]
    for action in plan:
        s.advance(next(chunks))
        s.advance(next(chunks))
        if action is not None:
            action()
    s.advance(500)
    assert any(t.to_state == "safe" for t in s.transitions)  # the plan includes a trip and a reset
    again = replay(cfg, s.log, until_step=s.step)
    assert np.array_equal(again.rows(), s.rows())
    assert [(t.time_s, t.to_state) for t in again.transitions] == [(t.time_s, t.to_state) for t in s.transitions]
