"""The live session's state machine: states, the legal transitions, and their log.

::

    starting -> running -> (tripped | e_stopped) -> safe -> ended
                running <-> paused,   safe -> running (reset, acknowledged)

Every transition is a :class:`Transition` with the session time, the reason and who
caused it (``"operator"``, ``"limit:<name>"``, ``"watchdog"``, ``"server"``, ``"sequence"``
or a client's name).  A transition not in :data:`TRANSITIONS` raises
:class:`IllegalTransitionError`; the machine never changes state silently.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from engine_core.errors import EngineCoreError

SessionState = Literal["starting", "running", "paused", "tripped", "e_stopped", "safe", "ended"]

#: Allowed successors of each state.
TRANSITIONS: dict[SessionState, frozenset[SessionState]] = {
    "starting": frozenset({"running", "ended"}),
    "running": frozenset({"paused", "tripped", "e_stopped", "ended"}),
    "paused": frozenset({"running", "tripped", "e_stopped", "ended"}),
    "tripped": frozenset({"safe", "e_stopped", "ended"}),
    "e_stopped": frozenset({"safe", "ended"}),
    "safe": frozenset({"running", "e_stopped", "ended"}),
    "ended": frozenset(),
}
#: States in which the bench follows the operator's (or the sequence's) demand.
OPERATING: frozenset[SessionState] = frozenset({"running", "paused"})


class StateRefusedError(EngineCoreError, ValueError):
    """An operator action the session's present state does not accept (a command in the safe state)."""

    def __init__(self, state: SessionState, action: str) -> None:
        super().__init__(f"the session is {state}; {action} are not accepted")
        self.state = state


class CoastDownPendingError(StateRefusedError):
    """A reset asked for before the safe state's coast-down tail is recorded."""

    def __init__(self, remaining_s: float, tail_s: float) -> None:
        EngineCoreError.__init__(
            self,
            f"the coast-down tail is still being recorded: {remaining_s:.1f} s of {tail_s:g} s remain; "
            "a reset is accepted once it is recorded",
        )
        self.state = "safe"
        self.remaining_s = remaining_s


class InterlockError(EngineCoreError, ValueError):
    """A command the unload interlock refuses without an explicit ``confirm``: it would unload the dyno under load."""

    def __init__(self, condition: str) -> None:
        super().__init__(f"interlock: {condition}; send confirm = true to do it anyway")
        self.condition = condition


class IllegalTransitionError(EngineCoreError, ValueError):
    """A transition the session's state machine does not allow (e.g. ``ended -> running``)."""

    def __init__(self, from_state: SessionState, to_state: SessionState, action: str = "") -> None:
        allowed = ", ".join(sorted(TRANSITIONS[from_state])) or "none (final state)"
        what = f"{action}: " if action else ""
        super().__init__(f"{what}the session is {from_state}; it cannot go to {to_state} (allowed from {from_state}: {allowed})")
        self.from_state = from_state
        self.to_state = to_state


@dataclass(frozen=True)
class Transition:
    """One state change: when (session time), from where to where, why and by whom."""

    time_s: float
    from_state: SessionState
    to_state: SessionState
    reason: str
    by: str


@dataclass
class StateMachine:
    """Current state plus the full transition log, starting in ``starting``."""

    state: SessionState = "starting"
    history: list[Transition] = field(default_factory=list)

    def can(self, to_state: SessionState) -> bool:
        """Whether ``to_state`` is a legal successor of the current state."""
        return to_state in TRANSITIONS[self.state]

    def go(self, to_state: SessionState, *, time_s: float, reason: str, by: str, action: str = "") -> Transition:
        """Make a transition and log it; raises :class:`IllegalTransitionError` if it is not allowed."""
        if not self.can(to_state):
            raise IllegalTransitionError(self.state, to_state, action)
        t = Transition(float(time_s), self.state, to_state, reason, by)
        self.state = to_state
        self.history.append(t)
        return t
