"""Request and response models of the REST API (the Public / Update families)."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictBool, computed_field, model_validator

from engine_core import (
    BenchSummary,
    CruiseSummary,
    DatasetIdentificationSummary,
    DynoMode,
    EngineMode,
    EngineTorqueNm,
    IdentificationSummary,
    LiveSummary,
    MultiLineText,
    PaperSummary,
    ReplaySummary,
    RunKindName,
    SequenceSummary,
    SingleLineText,
    SweepSummary,
    ValidationSummary,
    has_warnings,
)

SortKey = Literal["created_at", "-created_at", "duration", "-duration", "wall_duration", "-wall_duration"]
RunStatusName = Literal[
    "queued",
    "running",
    "succeeded",
    "failed",
    "cancelled",
    "tripped",
    "interrupted",
    "stopped",
    "e_stopped",
    "unattended",
    "shutdown",
]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ChannelInfo(BaseModel):
    name: str
    unit: str


class RunCreated(BaseModel):
    id: str
    kind: RunKindName
    status: RunStatusName
    url: str
    stream_url: str


class ModelSummary(BaseModel):
    id: str
    run_id: str
    name: str
    created_at: datetime
    method: str | None = Field(description="ss, narx, hw or tf")
    throttle_deg: float | None = Field(description="operating throttle the model was identified at [deg]")
    speed_rpm: float | None = Field(description="operating speed the model was identified at [rpm]; None for older models")
    fit_percent: float | None = Field(default=None, description="free-run fit on held-out data [%] (validation range or record)")
    order: int | None = Field(default=None, description="model order (states or poles)")
    source: str = Field(default="run", description="what the model was identified from: run (simulated) or dataset (measured)")


class ModelPublic(ModelSummary):
    data: dict[str, Any]


class ModelList(BaseModel):
    """One page of the stored models, newest first."""

    items: list[ModelSummary]
    total: int
    has_more: bool = Field(description="a page follows this one")
    next_cursor: str | None = Field(description="pass as cursor for the next page (keyset, as the run list's)")
    limit: int
    offset: int


class RunSummary(BaseModel):
    id: str
    kind: RunKindName
    status: RunStatusName
    label: str
    seed: int
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    wall_duration_s: float | None
    sim_duration_s: float
    progress: float
    reason: str
    n_samples: int
    rerun_of: str | None = Field(description="the run this one reruns (POST /api/runs/{id}/rerun)")
    created_by: str = ""
    sweep_id: str | None = Field(default=None, description="the sweep this run is a member of")

    @computed_field(  # type: ignore[prop-decorator]
        description="the run succeeded with warnings (a cruise design above its stated Ms bound): "
        "its reason says which, its summary lists them"
    )
    @property
    def has_warnings(self) -> bool:
        return has_warnings(self.status, self.reason)


class LiveInfo(BaseModel):
    lease_held: bool
    lease_holder: str | None = None
    demand: dict[str, Any] | None
    state: str | None = Field(
        default=None, description="the session's state machine state (GET /api/runs/{id}/live for all of it)"
    )


#: A stored run's summary: the typed document of its kind (a run stored before its kind was typed: a plain document).
RunSummaryDoc = (
    BenchSummary
    | LiveSummary
    | SequenceSummary
    | ReplaySummary
    | IdentificationSummary
    | DatasetIdentificationSummary
    | ValidationSummary
    | CruiseSummary
    | PaperSummary
    | SweepSummary
    | dict[str, Any]
)


class RunPublic(RunSummary):
    notes: str
    config: dict[str, Any]
    code_version: str
    progress_message: str
    summary: RunSummaryDoc = Field(
        description="each run kind's typed summary (bench: BenchSummary, live: LiveSummary, cruise: CruiseSummary, ...); "
        "a run stored by an older version: its plain document"
    )
    events: list[dict[str, Any]]
    models: list[ModelSummary]
    channels: list[ChannelInfo]
    live: LiveInfo | None = None


#: The run list counts its matches up to this many, so a page costs the same at any history size.
LIST_COUNT_CAP = 1000


class RunList(BaseModel):
    """One page of the history."""

    items: list[RunSummary]
    total: int = Field(description=f"matching runs, exact up to {LIST_COUNT_CAP}; at the cap, a lower bound (total_capped)")
    total_capped: bool = Field(description="more runs match than total says")
    has_more: bool = Field(description="a page follows this one")
    next_cursor: str | None = Field(
        description="pass as cursor for the next page (same sort and filters), read from the index however deep (every sort)"
    )
    limit: int
    offset: int


class RunUpdate(Strict):
    """Annotation of a run; omitted fields are left unchanged."""

    label: SingleLineText | None = Field(default=None, max_length=200)
    notes: MultiLineText | None = Field(default=None, max_length=20_000)


class SignalsPublic(BaseModel):
    run_id: str
    source: Literal["stored", "live", "stream", "none"]
    n_samples: int = Field(description="samples in the window before decimation")
    decimated: bool
    t: list[float | None]
    channels: dict[str, list[float | None]]
    units: dict[str, str]


class StationaryPointPublic(BaseModel):
    """One recorded stationary point of a sequence: each channel's mean and standard deviation over
    ``t0_s``..``t1_s`` (the last ``record_s`` of the step's dwell)."""

    step: int = Field(ge=1, description="the sequence step that recorded it, from 1")
    label: str
    t0_s: float
    t1_s: float
    mean: dict[str, float]
    std: dict[str, float]


class LiveCommandIn(Strict):
    """An operator command; the mode pair is (``dyno_mode``, ``engine_mode``): n/α, T/α, off/α, n/T, T/n.

    Numbers are strict: ``"throttle_deg": "8"`` (a string) is a 422, as in run documents.
    """

    model_config = ConfigDict(extra="forbid", strict=True)

    throttle_deg: float | None = Field(default=None, ge=0.0, le=90.0, description="throttle [deg], 0-90 (engine mode throttle)")
    dyno_mode: DynoMode | None = None
    setpoint_rpm: float | None = Field(
        default=None, ge=0.0, le=8000.0, description="speed setpoint [rpm], 0-8000: the dyno's, or the engine's in T/n"
    )
    load_torque_nm: float | None = Field(default=None, ge=-300.0, le=300.0, description="torque-mode load [Nm], -300..300")
    engine_mode: EngineMode | None = Field(
        default=None, description="throttle (position), torque (n/T, with dyno speed) or speed (T/n, with dyno torque)"
    )
    engine_torque_nm: EngineTorqueNm | None = Field(
        default=None, description="engine torque setpoint of n/T [Nm]; checked against the engine's envelope at the present speed"
    )
    confirm: StrictBool = Field(
        default=False,
        description="the operator confirmed a command the unload interlock holds (dyno off or a load drop under load); "
        "without it such a command is a 409 naming confirm",
    )

    @model_validator(mode="after")
    def _something(self) -> LiveCommandIn:
        if all(v is None for k, v in self.__dict__.items() if k != "confirm"):
            names = [n for n in type(self).model_fields if n != "confirm"]
            raise ValueError(f"give at least one of {', '.join(names)}")
        return self


class DemandPublic(BaseModel):
    throttle_deg: float
    dyno_mode: str
    setpoint_rpm: float
    load_torque_nm: float
    engine_mode: str
    engine_torque_nm: float


class LeasePublic(BaseModel):
    token: str
    expires_in_s: float
    holder: str = "local"


class RunStatusPublic(BaseModel):
    """The answer to a cancel, stop or e-stop: what the server has done by the time it answers."""

    id: str
    status: Literal["cancelling", "stopping"] | RunStatusName = Field(
        description="cancelling: the job is told to stop (its final status follows on the stream and in GET); "
        "stopping: the live session is ending (its final status is 'stopped', or 'e_stopped' / 'tripped' when a stop "
        "ends a session held in the safe state by that e-stop or trip); "
        "e_stopped: the emergency stop is done (the session is in its safe state); "
        "a stop or e-stop repeated after the session ended answers its final status (idempotent)"
    )


class HealthCheck(BaseModel):
    """One check of ``/api/health``: the database, the data directory or the workers."""

    name: Literal["database", "data_dir", "workers"]
    ok: bool
    detail: str


class Health(BaseModel):
    status: Literal["ok", "failing"]
    workers_ready: bool
    active_jobs: int
    live_sessions: int
    checks: list[HealthCheck] = []
    failing: list[str] = []


class Meta(BaseModel):
    version: str
    code_version: str
    run_kinds: list[str]
    channels: list[ChannelInfo]
    plotly_url: str
    run_statuses: list[str]
    limits: dict[str, float | int]
    paper_figures: dict[str, Any]


class ErrorDetail(BaseModel):
    status: int = Field(description="the HTTP status again")
    code: str = Field(
        description="stable machine code: invalid (every 422), not_found, conflict, forbidden_origin, payload_too_large, unavailable, ..."
    )
    message: str = Field(description="what is wrong and the allowed range or the next step")
    field: str | None = Field(description="dotted path of the offending field or header, if one is to blame")


class ErrorResponse(BaseModel):
    """The body of every error response (4xx and 5xx)."""

    error: ErrorDetail
