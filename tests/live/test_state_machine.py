"""The live session's state machine: every legal transition, every illegal one, and the
session actions that drive it (oracle: the transition table in the issue)."""

from __future__ import annotations

import itertools

import pytest

from engine_core.config import LiveConfig
from engine_core.errors import EngineCoreError
from engine_core.live import TRANSITIONS, IllegalTransitionError, LiveSession, StateMachine
from engine_core.live.state import SessionState

STATES: tuple[SessionState, ...] = ("starting", "running", "paused", "tripped", "e_stopped", "safe", "ended")
#: The issue's diagram, written out independently of the module's table.
EXPECTED = {
    ("starting", "running"),
    ("starting", "ended"),
    ("running", "paused"),
    ("running", "tripped"),
    ("running", "e_stopped"),
    ("running", "ended"),
    ("paused", "running"),
    ("paused", "tripped"),
    ("paused", "e_stopped"),
    ("paused", "ended"),
    ("tripped", "safe"),
    ("tripped", "e_stopped"),
    ("tripped", "ended"),
    ("e_stopped", "safe"),
    ("e_stopped", "ended"),
    ("safe", "running"),
    ("safe", "e_stopped"),
    ("safe", "ended"),
}


def machine_in(state: SessionState) -> StateMachine:
    return StateMachine(state=state)


def test_the_table_is_the_issues_diagram() -> None:
    assert {(a, b) for a, bs in TRANSITIONS.items() for b in bs} == EXPECTED


@pytest.mark.parametrize(("src", "dst"), sorted(EXPECTED))
def test_every_legal_transition_is_logged_with_time_reason_and_who(src: SessionState, dst: SessionState) -> None:
    m = machine_in(src)
    t = m.go(dst, time_s=1.25, reason="because", by="tester")
    assert m.state == dst
    assert m.history == [t]
    assert (t.time_s, t.from_state, t.to_state, t.reason, t.by) == (1.25, src, dst, "because", "tester")


@pytest.mark.parametrize(("src", "dst"), sorted(set(itertools.product(STATES, STATES)) - EXPECTED))
def test_every_illegal_transition_is_refused_and_changes_nothing(src: SessionState, dst: SessionState) -> None:
    m = machine_in(src)
    with pytest.raises(IllegalTransitionError) as info:
        m.go(dst, time_s=0.0, reason="x", by="tester")
    assert isinstance(info.value, EngineCoreError) and isinstance(info.value, ValueError)
    assert f"the session is {src}; it cannot go to {dst}" in str(info.value)
    assert m.state == src and m.history == []


def short_session(**cfg: object) -> LiveSession:
    return LiveSession.start(LiveConfig(**{"max_duration_s": 30.0, **cfg}))  # type: ignore[arg-type]


def states(s: LiveSession) -> list[tuple[str, str]]:
    return [(t.from_state, t.to_state) for t in s.transitions]


def test_session_actions_walk_the_machine() -> None:
    s = short_session(safe_state={"tail_s": 0.2})  # the reset waits for the coast-down tail: 200 samples
    assert states(s) == [("starting", "running")] and s.transitions[0].reason.startswith(
        "started in dyno speed control at 2000 rpm"
    )
    s.advance(100)
    s.pause(by="alice")
    s.advance(100)
    s.resume(by="alice")
    s.emergency_stop(by="bob")
    s.advance(200)
    assert s.state == "safe"
    s.reset(by="alice", acknowledge=True)
    s.advance(50)
    s.stop("operator", by="alice")
    assert states(s) == [
        ("starting", "running"),
        ("running", "paused"),
        ("paused", "running"),
        ("running", "e_stopped"),
        ("e_stopped", "safe"),
        ("safe", "running"),
        ("running", "ended"),
    ]
    assert [t.by for t in s.transitions][1:] == ["alice", "alice", "bob", "bob", "alice", "alice"]
    times = [t.time_s for t in s.transitions]
    assert times == sorted(times) and times[1] == pytest.approx(0.1) and times[3] == pytest.approx(0.2)
    assert s.status == "stopped"  # reset after the e-stop: the end is the operator's stop


def test_illegal_session_actions_raise() -> None:
    s = short_session()
    with pytest.raises(IllegalTransitionError):
        s.resume()
    with pytest.raises(IllegalTransitionError):
        s.reset(acknowledge=True)
    s.emergency_stop()
    with pytest.raises(IllegalTransitionError):
        s.pause()
    with pytest.raises(ValueError, match="acknowledge"):
        s.reset(acknowledge=False)
    s.stop("operator")
    assert s.status == "e_stopped" and "emergency stop by operator" in s.reason
    for action in (s.pause, s.resume, s.emergency_stop):
        with pytest.raises(IllegalTransitionError):
            action()
    with pytest.raises(ValueError, match="commands are not accepted"):
        s.command(throttle_deg=5.0)
    assert len(s.advance(100)) == 0  # nothing is simulated after the end


@pytest.mark.parametrize(
    ("how", "status", "by"),
    [
        ("operator", "stopped", "operator"),
        ("cancel", "cancelled", "operator"),
        ("unattended", "unattended", "watchdog"),
        ("shutdown", "shutdown", "server"),
    ],
)
def test_each_stop_is_its_own_end_status(how: str, status: str, by: str) -> None:
    s = short_session()
    s.advance(10)
    s.stop(how, unattended_s=3.0)  # type: ignore[arg-type]
    assert (s.state, s.status, s.transitions[-1].by) == ("ended", status, by)


def test_reaching_the_session_limit_succeeds() -> None:
    s = short_session(max_duration_s=0.5)
    s.advance(1000)
    assert (s.state, s.status) == ("ended", "succeeded") and len(s.rows()) == 500


def test_start_mode_is_the_requested_one_never_inherited() -> None:
    off = short_session(dyno={"mode": "off"})
    assert off.demand.dyno_mode == "off"
    fresh = short_session()  # a new session after an Off one
    assert fresh.demand.dyno_mode == "speed" and fresh.demand.setpoint_rpm == 2000.0
    rows = fresh.advance(2000)
    assert abs(rows[-1, 1] - 2000.0) < 1.0  # held at its setpoint, not run up
