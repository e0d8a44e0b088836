"""Request and response models of the REST API (the Public / Update families)."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

SortKey = Literal["created_at", "-created_at", "duration", "-duration", "wall_duration", "-wall_duration"]
RunStatusName = Literal["queued", "running", "succeeded", "failed", "cancelled", "tripped", "interrupted"]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ChannelInfo(BaseModel):
    name: str
    unit: str


class RunCreated(BaseModel):
    id: str
    kind: str
    status: str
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


class ModelPublic(ModelSummary):
    data: dict[str, Any]


class ModelList(BaseModel):
    items: list[ModelSummary]
    total: int
    limit: int
    offset: int


class RunSummary(BaseModel):
    id: str
    kind: str
    status: str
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
    rerun_of: str | None


class LiveInfo(BaseModel):
    lease_held: bool
    demand: dict[str, Any] | None


class RunPublic(RunSummary):
    notes: str
    config: dict[str, Any]
    code_version: str
    progress_message: str
    summary: dict[str, Any]
    events: list[dict[str, Any]]
    models: list[ModelSummary]
    channels: list[ChannelInfo]
    live: LiveInfo | None = None


class RunList(BaseModel):
    items: list[RunSummary]
    total: int
    limit: int
    offset: int


class RunUpdate(Strict):
    """Annotation of a run; omitted fields are left unchanged."""

    label: str | None = Field(default=None, max_length=200)
    notes: str | None = Field(default=None, max_length=20_000)


class SignalsPublic(BaseModel):
    run_id: str
    source: Literal["stored", "live", "stream", "none"]
    n_samples: int = Field(description="samples in the window before decimation")
    decimated: bool
    t: list[float | None]
    channels: dict[str, list[float | None]]
    units: dict[str, str]


class LiveCommandIn(Strict):
    throttle_deg: float | None = Field(default=None, ge=0.0, le=90.0, description="throttle [deg], 0-90")
    dyno_mode: Literal["speed", "torque", "off"] | None = None
    setpoint_rpm: float | None = Field(default=None, ge=0.0, le=8000.0, description="speed setpoint [rpm], 0-8000")
    load_torque_nm: float | None = Field(default=None, ge=-300.0, le=300.0, description="torque-mode load [Nm], -300..300")

    @model_validator(mode="after")
    def _something(self) -> LiveCommandIn:
        if all(v is None for v in (self.throttle_deg, self.dyno_mode, self.setpoint_rpm, self.load_torque_nm)):
            raise ValueError("give at least one of throttle_deg, dyno_mode, setpoint_rpm, load_torque_nm")
        return self


class DemandPublic(BaseModel):
    throttle_deg: float
    dyno_mode: str
    setpoint_rpm: float
    load_torque_nm: float


class LeasePublic(BaseModel):
    token: str
    expires_in_s: float


class RunStatusPublic(BaseModel):
    id: str
    status: str


class Health(BaseModel):
    status: Literal["ok"]
    workers_ready: bool
    active_jobs: int
    live_sessions: int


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
    code: str = Field(description="stable machine code, e.g. invalid_config, not_found, conflict, forbidden_origin")
    message: str = Field(description="what is wrong and the allowed range or the next step")
    field: str | None = Field(description="dotted path of the offending field or header, if one is to blame")


class ErrorResponse(BaseModel):
    """The body of every error response (4xx and 5xx)."""

    error: ErrorDetail
