"""Live bench operation: the session, its state machine and its staged limits."""

from engine_core.live.limits import LIMIT_CHANNELS, Alarm, LimitMonitor, LimitSpec
from engine_core.live.session import EndStatus, LiveCommand, LiveSession, LiveStatus, StopKind, UnloadInterlock, replay
from engine_core.live.state import (
    OPERATING,
    TRANSITIONS,
    CoastDownPendingError,
    IllegalTransitionError,
    InterlockError,
    SessionState,
    StateMachine,
    StateRefusedError,
    Transition,
)

__all__ = [
    "LIMIT_CHANNELS",
    "OPERATING",
    "TRANSITIONS",
    "Alarm",
    "CoastDownPendingError",
    "EndStatus",
    "IllegalTransitionError",
    "InterlockError",
    "LimitMonitor",
    "LimitSpec",
    "LiveCommand",
    "LiveSession",
    "LiveStatus",
    "SessionState",
    "StateMachine",
    "StateRefusedError",
    "StopKind",
    "Transition",
    "UnloadInterlock",
    "replay",
]
