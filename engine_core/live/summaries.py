"""Typed summaries of the runs a live session makes: the session itself, a batch sequence, a replay.

They reuse the session's own records (:class:`~engine_core.live.limits.Alarm`,
:class:`~engine_core.live.state.Transition`, :class:`~engine_core.live.sequence.StationaryPoint`),
so the stored document and the numerics cannot drift apart.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from engine_core.live.limits import Alarm
from engine_core.live.sequence import SkippedStep, StationaryPoint
from engine_core.live.state import SessionState, Transition
from engine_core.summaries import BenchSummary


class LiveSummary(BenchSummary):
    """Summary of a ``live`` session: the bench figures, its alarms, its state changes and its action log."""

    alarms: list[Alarm]
    transitions: list[Transition]
    action_log: list[dict[str, Any]] = Field(description="every operator action, replayable (the Rerun)")
    end_state: SessionState
    sequence_state: str | None = Field(default=None, description="the live sequence's state, if one ran")
    stationary_points: list[StationaryPoint] | None = None
    skipped_steps: list[SkippedStep] | None = Field(default=None, description="the live sequence's skipped steps, if one ran")


class SequenceSummary(BaseModel):
    """Summary of a batch ``sequence`` run: its state and the stationary-point table."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    n_samples: int = Field(ge=0)
    duration_s: float = Field(ge=0.0)
    sequence_state: str
    stationary_points: list[StationaryPoint]
    skipped_steps: list[SkippedStep] = Field(default_factory=list, description="steps ended early: index, label, time, who")
    alarms: list[Alarm]
    transitions: list[Transition]


class ReplaySummary(BaseModel):
    """Summary of a ``replay`` run: which live run it reproduced, with the replay's alarms and state changes."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    n_samples: int = Field(ge=0)
    duration_s: float = Field(ge=0.0)
    replay_of: str
    alarms: list[Alarm]
    transitions: list[Transition]
