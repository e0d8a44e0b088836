"""``/api/tuner``: the Cruise page's interactive PID tuner on a stored SS model (engine_core.control.tuner).

Computation only (nothing is stored); the tuned gains are saved by the client and used by a
cruise run's ``gains``.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

from fastapi import APIRouter, Depends
from pydantic import BaseModel, ConfigDict, Field

from engine_core import PointGains, ShaftParamsConfig
from server.errors import NotFound, Unprocessable
from server.permissions import require
from server.routes import get_service
from server.services import RunService

router = APIRouter(prefix="/api/tuner", tags=["tuner"])
Service = Annotated[RunService, Depends(get_service)]


class TunerRequest(BaseModel):
    """Tune to ``ms_target`` (or analyse hand-set ``gains``) on the stored SS model ``model_id``; numbers and
    booleans are strict (``"1.5"`` or ``"no"`` is a 422)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)

    model_id: Annotated[str, Field(max_length=64, description="a stored SS model (GET /api/models?method=ss)")]
    ms_target: Annotated[float, Field(ge=1.05, le=4.0, description="sensitivity-peak target: lower = slower, more robust")] = 1.5
    gains: PointGains | None = Field(
        default=None, description="hand-set gains to analyse instead of tuning (throttle_deg is the point's)"
    )
    derivative: bool = True
    speed_filter_hz: Annotated[float, Field(gt=0.0, le=500.0)] = 40.0
    shaft: ShaftParamsConfig = Field(default_factory=ShaftParamsConfig)
    load_step_nm: Annotated[float, Field(gt=0.0, le=100.0)] = 10.0


class TunerLoop(BaseModel):
    ms: float | None = Field(description="sensitivity peak; null when the closed loop is unstable (Ms unbounded)")
    gain_margin: float
    phase_margin_deg: float
    crossover_rad_s: float
    stable: bool


class TunerResponse(BaseModel):
    """Gains, margins and responses of one tuning (units in the names)."""

    model_id: str
    throttle_deg: float
    speed_rpm: float | None
    ms_target: float | None
    gains: dict[str, float]
    point_gains: PointGains = Field(description="the gains as a cruise run's `gains` item takes them (throttle_deg included)")
    loop: TunerLoop
    time_s: list[float]
    reference_speed_rpm: list[float]
    load_speed_rpm: list[float]
    load_throttle_deg: list[float]
    load_step_nm: float
    frequency_hz: list[float]
    loop_magnitude_db: list[float]
    loop_phase_deg: list[float]


@router.post("", responses={404: {}, 422: {}}, dependencies=[require("viewer", reads_only=True)])
def tune(body: TunerRequest, service: Service) -> TunerResponse:
    from engine_core import tune_stored_model  # the control stack loads here, off the server's start-up path

    try:
        stored = service.models.get_model(body.model_id)
    except NotFound as exc:  # the body's field, not a path's id
        raise NotFound(exc.message, field="model_id") from None
    data: dict[str, Any] = stored.data
    if data.get("method") != "ss":
        raise Unprocessable(
            f"model {body.model_id} is a {data.get('method')} model; the tuner works on SS models", field="model_id"
        )
    res = tune_stored_model(
        data["model"],
        ms_target=body.ms_target,
        gains=body.gains,
        shaft=body.shaft,
        speed_filter_hz=body.speed_filter_hz,
        derivative=body.derivative,
        load_step_nm=body.load_step_nm,
        speed_rpm=stored.speed_rpm,
        source=f"stored model {body.model_id}",
    )
    rep = res.report
    return TunerResponse(
        model_id=body.model_id,
        throttle_deg=float(data["model"]["u_offset"]),
        speed_rpm=stored.speed_rpm,
        ms_target=res.ms_target,
        gains=dict(res.gains.__dict__),
        point_gains=PointGains(throttle_deg=float(data["model"]["u_offset"]), **res.gains.__dict__),
        loop=TunerLoop(
            ms=rep.ms if math.isfinite(rep.ms) else None,
            gain_margin=rep.gain_margin,
            phase_margin_deg=rep.phase_margin_deg,
            crossover_rad_s=rep.crossover_rad_s,
            stable=rep.stable,
        ),
        time_s=list(res.time_s),
        reference_speed_rpm=list(res.reference_speed_rpm),
        load_speed_rpm=list(res.load_speed_rpm),
        load_throttle_deg=list(res.load_throttle_deg),
        load_step_nm=res.load_step_nm,
        frequency_hz=list(res.frequency_hz),
        loop_magnitude_db=list(res.loop_magnitude_db),
        loop_phase_deg=list(res.loop_phase_deg),
    )
