"""Request and response models of ``/api/datasets``."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from pydantic import BaseModel, Field

from engine_core import ChannelMapping, MultiLineText, SingleLineText
from server.schemas import ChannelInfo


class DatasetSummary(BaseModel):
    """One dataset in the list: what it is and where it came from."""

    id: str
    name: str
    created_at: datetime
    file_name: str
    file_format: str
    size_bytes: int
    sha256: str
    source_run_id: str | None
    n_samples: int
    dt_s: float
    sample_rate_hz: float
    duration_s: float
    mapped: bool
    created_by: str = Field(default="", description="who uploaded or made it (only they or an admin may change it)")


class DatasetPublic(DatasetSummary):
    """One dataset in full: channels with units, mapping, notes and what the import did."""

    notes: str
    channels: list[ChannelInfo]
    mapping: ChannelMapping | None
    import_notes: list[str]
    url: str


class DatasetList(BaseModel):
    """One page of the datasets, newest first (paged as the run list: by offset, or after ``next_cursor``)."""

    items: list[DatasetSummary]
    total: int
    has_more: bool = Field(description="a page follows this one")
    next_cursor: str | None = Field(description="pass as cursor for the next page, read from the index however deep")
    limit: int
    offset: int


class DatasetSignals(BaseModel):
    """A dataset's channels for plotting (decimated)."""

    n_samples: int
    decimated: bool
    max_points: int = Field(description="points per channel applied: the request's, at most signals_max_points")
    t: list[float]
    channels: dict[str, list[float]]
    units: dict[str, str]


class DatasetUpdate(BaseModel):
    """Fields a client may change after upload."""

    model_config = {"extra": "forbid"}

    name: Annotated[SingleLineText, Field(max_length=200)] | None = None
    notes: Annotated[MultiLineText, Field(max_length=20_000)] | None = None
    mapping: ChannelMapping | None = None


class DatasetUploadForm(BaseModel):
    """The form fields of an upload besides its ``file`` part (empty fields are left out)."""

    model_config = {"extra": "forbid"}

    name: Annotated[SingleLineText, Field(max_length=200, description="default: the file name without extension")] = ""
    notes: Annotated[MultiLineText, Field(max_length=20_000)] = ""
    time_column: Annotated[SingleLineText | None, Field(max_length=200, description="time column [s]; default time_s/time/t")] = (
        None
    )
    sample_time_s: Annotated[float | None, Field(gt=0.0, le=3600.0, description="row spacing of a file without time [s]")] = None
    units: Annotated[str | None, Field(max_length=20_000, description='JSON object column -> unit, e.g. {"torque": "Nm"}')] = None
    mapping: Annotated[str | None, Field(max_length=20_000, description="JSON channel mapping (ChannelMapping)")] = None


class DatasetFromRun(BaseModel):
    """Turn a finished run's signals into a dataset."""

    model_config = {"extra": "forbid"}

    run_id: Annotated[str, Field(min_length=1, max_length=64)]
    name: Annotated[SingleLineText, Field(max_length=200)] = ""
    mapping: ChannelMapping | None = None


def dataset_fields(row: Any) -> dict[str, Any]:
    """Summary fields of a :class:`~server.db.DatasetRow`."""
    return {
        "id": row.id,
        "name": row.name,
        "created_at": row.created_at,
        "file_name": row.file_name,
        "file_format": row.file_format,
        "size_bytes": row.size_bytes,
        "sha256": row.sha256,
        "source_run_id": row.source_run_id,
        "n_samples": row.n_samples,
        "dt_s": row.dt_s,
        "sample_rate_hz": 1.0 / row.dt_s if row.dt_s else 0.0,
        "duration_s": row.n_samples * row.dt_s,
        "mapped": row.mapping is not None,
        "created_by": row.created_by,
    }
