"""Which columns of a dataset are time, input and output (or the Eq. 17 signals)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from engine_core.errors import DatasetError
from engine_core.text import SingleLineText

_Name = Annotated[SingleLineText, Field(min_length=1, max_length=200)]


class _Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class BenchParameters(_Frozen):
    """The known parts of the loop for the paper's Eq. 17 reconstruction (user-entered).

    Defaults are the paper's Table 3 shaft and a 2nd-order 15 Hz ``G_filter``.
    """

    inertia_kgm2: Annotated[float, Field(gt=0.0, le=100.0, description="shaft inertia J [kg m^2]")] = 0.155
    friction_nms_per_rad: Annotated[float, Field(ge=0.0, le=100.0, description="viscous friction B [N m s/rad]")] = 0.089
    filter_order: Annotated[int, Field(ge=1, le=8, description="order of the low-pass G_filter")] = 2
    filter_cutoff_hz: Annotated[float, Field(gt=0.0, le=500.0, description="cutoff of G_filter [Hz]")] = 15.0


class ChannelMapping(_Frozen):
    """Roles of a dataset's columns.

    ``output_mode = "direct"`` takes ``output`` as the measured torque; ``"eq17"`` rebuilds
    the engine torque from ``speed`` and ``dyno_torque`` (the torque the dyno absorbs,
    positive when braking) with :class:`BenchParameters` (paper Eq. 17).
    """

    time: _Name | None = Field(default=None, description="time column [s]; None = a uniform grid from sample_time_s")
    input: _Name = Field(description="input column, e.g. throttle_deg")
    output_mode: Literal["direct", "eq17"] = "direct"
    output: _Name | None = Field(default=None, description="output column (direct mode), e.g. engine_torque_nm")
    speed: _Name | None = Field(default=None, description="measured speed column [rpm] (eq17 mode)")
    dyno_torque: _Name | None = Field(default=None, description="dyno torque column [Nm] (eq17 mode)")
    bench: BenchParameters = Field(default_factory=BenchParameters)

    @model_validator(mode="after")
    def _roles(self) -> ChannelMapping:
        if self.output_mode == "direct" and self.output is None:
            raise ValueError("output is required when output_mode is 'direct'")
        if self.output_mode == "eq17" and (self.speed is None or self.dyno_torque is None):
            raise ValueError("speed and dyno_torque are required when output_mode is 'eq17'")
        return self

    def roles(self) -> dict[str, str]:
        """Role -> column of every role in use."""
        names = ["time", "input"] + (["output"] if self.output_mode == "direct" else ["speed", "dyno_torque"])
        return {r: getattr(self, r) for r in names if getattr(self, r) is not None}

    def check_against(self, columns: list[str]) -> None:
        """Refuse a column mapped twice or a column the dataset does not have.

        Raises
        ------
        DatasetError
            ``field`` is ``mapping.<role>``.
        """
        seen: dict[str, str] = {}
        for role, column in self.roles().items():
            if column in seen:
                raise DatasetError(
                    f"mapping.{role}", f"column {column!r} is already mapped as {seen[column]}; map each column once"
                )
            seen[column] = role
            if column not in columns:
                raise DatasetError(f"mapping.{role}", f"no column {column!r}; the dataset has: {', '.join(columns)}")
