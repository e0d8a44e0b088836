"""The preprocessing steps of a dataset identification, as a typed, frozen document.

Every step is explicit and recorded with the model (``options.preprocessing``), so a fit
is reproducible from its run document alone.  Nothing here changes the sample rate
unless ``resample_to_hz`` says so.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


class _Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class TimeRange(_Frozen):
    """A closed time interval of the record [s]."""

    start_s: Annotated[float, Field(ge=0.0, le=1e7)]
    end_s: Annotated[float, Field(gt=0.0, le=1e7)]

    @model_validator(mode="after")
    def _order(self) -> TimeRange:
        if self.end_s <= self.start_s:
            raise ValueError(f"end_s ({self.end_s:g}) must exceed start_s ({self.start_s:g})")
        return self


class FilterSpec(_Frozen):
    """Zero-phase Butterworth filter applied to input and output alike before estimation."""

    type: Literal["lowpass", "bandpass"]
    low_hz: Annotated[float, Field(gt=0.0, le=1e5, description="lower edge [Hz] (bandpass)")] | None = None
    high_hz: Annotated[float, Field(gt=0.0, le=1e5, description="cutoff / upper edge [Hz]")]
    order: Annotated[int, Field(ge=1, le=8)] = 4

    @model_validator(mode="after")
    def _edges(self) -> FilterSpec:
        if self.type == "bandpass" and (self.low_hz is None or self.low_hz >= self.high_hz):
            raise ValueError("a bandpass needs low_hz below high_hz")
        return self


class Preprocessing(_Frozen):
    """What is done to a dataset before estimation, in this order.

    1. the Eq. 17 reconstruction (if the mapping asks for it), at the native rate;
    2. range selection (``estimation_range``, ``validation_range``; default: first 70 % /
       last 30 %);
    3. offset removal: ``u_offset`` / ``y_offset`` given, else the estimation range's mean
       (``detrend = "mean"``) or its least-squares line (``"linear"``);
    4. optional filter;
    5. optional resampling to ``resample_to_hz`` with an anti-alias filter (None keeps the
       native rate: the default never changes it).
    """

    estimation_range: TimeRange | None = None
    validation_range: TimeRange | None = None
    detrend: Literal["none", "mean", "linear"] = "mean"
    u_offset: Annotated[float, Field(ge=-1e9, le=1e9)] | None = None
    y_offset: Annotated[float, Field(ge=-1e9, le=1e9)] | None = None
    filter: FilterSpec | None = None
    resample_to_hz: Annotated[float, Field(gt=0.0, le=1e6, description="model sample rate [Hz]; None = native")] | None = None
