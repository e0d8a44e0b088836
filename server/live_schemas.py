"""Request and response models of live-session control (state, alarms, limits, ramps)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, StrictBool

from engine_core import RampRatesConfig, StagedLimitConfig

SessionStateName = Literal["starting", "running", "paused", "tripped", "e_stopped", "safe", "ended"]


class TransitionPublic(BaseModel):
    time_s: float
    from_state: SessionStateName
    to_state: SessionStateName
    reason: str
    by: str


class AlarmPublic(BaseModel):
    id: int
    time_s: float = Field(description="session time the alarm fired [s]")
    limit: str
    channel: str
    level: Literal["warning", "trip", "clamp"]
    value: float = Field(description="the channel's value when it fired (an emergency stop: the speed then)")
    limit_value: float | None = Field(description="the level crossed; none for an emergency stop (limit emergency_stop)")
    unit: str
    reaction: str
    cleared_time_s: float | None
    acknowledged_by: str | None
    acknowledged_time_s: float | None = Field(default=None, description="the session time it was acknowledged at [s]")
    acknowledged_at: str | None = Field(description="the wall clock it was acknowledged at (UTC, ISO 8601); none in a batch run")
    by: str | None = Field(default=None, description="who raised it: an emergency stop's operator; none for a limit or a clamp")


class LimitPublic(BaseModel):
    name: str
    channel: str
    unit: str
    warning: float
    trip: float
    delay_s: float
    reaction: str
    rig_limit: float | None = Field(description="the rig's hard limit this trip may not exceed, if any")


class RangePublic(BaseModel):
    min: float
    max: float


class UnloadInterlockPublic(BaseModel):
    """Above either figure a command that unloads the dyno (off, or torque control at no more than ``torque_nm``) needs confirm."""

    torque_nm: float = Field(description="absorbed torque above which unloading needs confirm [Nm]")
    speed_rpm: float = Field(description="shaft speed above which unloading needs confirm [rpm]")


class SkippedStepPublic(BaseModel):
    """A sequence step the operator ended early."""

    step: int = Field(ge=1, description="the step's number, from 1")
    label: str
    time_s: float = Field(description="session time the step was ended [s]")
    by: str


class SequenceProgressPublic(BaseModel):
    """Where a live sequence is: its state, the present step (from 1; 0 before the first) and phase."""

    state: Literal["running", "completed", "aborted", "failed"]
    step: int = Field(ge=0)
    n_steps: int = Field(ge=1)
    label: str
    phase: Literal["start", "settle", "dwell"]
    n_points: int = Field(ge=0, description="stationary points recorded so far")
    skipped: list[SkippedStepPublic] = Field(default_factory=list, description="steps skipped so far")


class LiveStatePublic(BaseModel):
    """A live session as the console renders it: the server's state, never a copy in the page."""

    state: SessionStateName
    safe_cause: str = Field(description="tripped or e_stopped while in the safe state")
    safe_detail: str
    tail_done: bool = Field(description="the coast-down tail is recorded; the bench holds until reset")
    tail_remaining_s: float = Field(
        default=0.0, ge=0.0, description="coast-down still to record before a reset is accepted [s]; 0 outside the safe state"
    )
    time_s: float
    readouts: dict[str, float] = Field(description="the last recorded sample of speed, torques and throttle")
    lease_held: bool
    demand: dict[str, float | str]
    mode_pair: str = Field(description="n/α, T/α, off/α, n/T (engine torque control) or T/n (engine speed control)")
    engine_control: str | None = Field(description="the engine's designed torque and speed controllers; none: throttle only")
    ranges: dict[str, RangePublic] = Field(description="allowed range of each numeric command at the present operating point")
    ramps: RampRatesConfig
    unload_interlock: UnloadInterlockPublic | None = Field(default=None, description="the unload interlock's thresholds")
    limits: list[LimitPublic]
    alarms: list[AlarmPublic]
    transitions: list[TransitionPublic]
    sequence: SequenceProgressPublic | None = Field(default=None, description="the live sequence this session runs, if any")


class ResetIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    acknowledge: StrictBool = Field(description="the alarms are acknowledged with the reset; must be true (a JSON boolean)")


class LimitIn(StagedLimitConfig):
    """A staged limit to set live (its ``name`` says which); numbers are strict (``"5000"`` is a 422)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True, strict=True)


class RampsIn(RampRatesConfig):
    """Set-point ramp rates to set live; numbers are strict (``"500"`` is a 422)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True, strict=True)
