"""``/api/health`` and ``/api/meta``."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Response

import engine_core
from engine_core import CHANNELS, PAPER_FIGURES, RUN_KINDS
from server import schemas as S
from server.db import RUN_STATUSES
from server.health import health_report
from server.permissions import public, require
from server.routes import get_service
from server.routes.static import plotly_url
from server.services import RunService
from server.version import code_version

router = APIRouter(prefix="/api", tags=["meta"])
Service = Annotated[RunService, Depends(get_service)]


@router.get("/health", dependencies=[public()], responses={503: {"model": S.Health}})
async def health(service: Service, response: Response) -> S.Health:
    """Database (a real query), data directory (writable, free space) and workers; 503 naming what failed."""
    report = health_report(service.settings, service.db, service.jobs, service.live.count())
    if report.failing:
        response.status_code = 503
    return report


@router.get("/meta", dependencies=[require("viewer")])
async def meta(service: Service) -> S.Meta:
    s = service.settings
    return S.Meta(
        version=engine_core.__version__,
        code_version=code_version(),
        run_kinds=list(RUN_KINDS),
        channels=[S.ChannelInfo(name=n, unit=u) for n, u in CHANNELS],
        plotly_url=plotly_url(),
        run_statuses=list(RUN_STATUSES),
        paper_figures=PAPER_FIGURES,
        limits={
            "max_run_duration_s": s.max_run_duration_s,
            "max_workers": s.max_workers,
            "max_queued_jobs": s.max_queued_jobs,
            "job_time_limit_s": s.job_time_limit_s,
            "max_live_sessions": s.max_live_sessions,
            "live_lease_s": s.live_lease_s,
            "stream_max_frame_rate_hz": s.stream_max_frame_rate_hz,
            "stream_sample_rate_hz": s.stream_sample_rate_hz,
            "max_body_bytes": s.max_body_bytes,
            "signals_default_max_points": s.signals_default_max_points,
        },
    )
