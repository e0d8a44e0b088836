"""``/api/runs``: create, list, get, annotate, cancel, rerun, delete, signals, export."""

from __future__ import annotations

from collections.abc import AsyncIterator, Callable, Iterator
from datetime import datetime
from typing import Annotated, Any

import anyio
from fastapi import APIRouter, Depends, Header, Query, Request, Response
from fastapi.responses import StreamingResponse
from starlette.concurrency import run_in_threadpool

from server import schemas as S
from server.errors import Unprocessable
from server.permissions import require
from server.routes import get_service, json_document
from server.services import ListQuery, RunService

router = APIRouter(prefix="/api/runs", tags=["runs"])
Service = Annotated[RunService, Depends(get_service)]

#: Request examples shown by /docs ("Try it out" starts from the first); a test posts every one.
RUN_EXAMPLES: dict[str, dict[str, Any]] = {
    "bench_steps": {
        "summary": "Bench: throttle steps 5 -> 10 -> 3 deg at 2000 rpm",
        "value": {"kind": "bench", "duration_s": 8, "throttle": {"type": "steps", "initial_deg": 5, "steps": [[1, 10], [4, 3]]}},
    },
    "bench_chirp": {
        "summary": "Bench: the paper's chirp (Eq. 18) around 5 deg",
        "value": {
            "kind": "bench",
            "duration_s": 22,
            "throttle": {
                "type": "chirp",
                "offset_deg": 5,
                "amplitude_deg": 1,
                "start_hz": 0.1,
                "end_hz": 10,
                "duration_s": 20,
                "start_s": 1,
            },
            "noise": {"speed_noise_rpm": 0.5},
            "seed": 7,
        },
    },
    "bench_torque_mode": {
        "summary": "Bench: dyno in torque mode with a load ramp",
        "value": {
            "kind": "bench",
            "duration_s": 6,
            "initial": {"throttle_deg": 5},
            "dyno": {"mode": "torque", "load": {"type": "ramp", "start_nm": 60, "end_nm": 50, "start_s": 1, "end_s": 4}},
        },
    },
    "identification": {"summary": "Identification at 5 deg, 2000 rpm (SS, NARX, HW, TF)", "value": {"kind": "identification"}},
    "validation": {"summary": "Closed-loop validation of the three models (Fig. 15)", "value": {"kind": "validation"}},
    "cruise": {"summary": "Gain-scheduled cruise with the observer", "value": {"kind": "cruise"}},
    "paper": {"summary": "The whole paper in one run", "value": {"kind": "paper"}},
    "live": {"summary": "A live session (then take the lease and send commands)", "value": {"kind": "live"}},
    "sequence": {
        "summary": "Test sequence as a batch: speed steps with settle, dwell and stationary points",
        "value": {
            "kind": "sequence",
            "max_duration_s": 60,
            "sequence": [
                {
                    "label": f"{n} rpm",
                    "dyno_mode": "speed",
                    "setpoint_rpm": n,
                    "throttle_deg": 8,
                    "ramps": {"speed_rpm_per_s": 1000},
                    "settle": {"band_rpm": 5, "hold_s": 0.5, "timeout_s": 10},
                    "dwell_s": 1.5,
                    "record_s": 1,
                }
                for n in (1500, 2500, 3500)
            ],
        },
    },
    "replay": {
        "summary": "Replay of a live session's action log (what Rerun of a live run posts)",
        "value": {
            "kind": "replay",
            "until_step": 3000,
            "action_log": [{"step": 1000, "action": "command", "by": "operator", "args": {"throttle_deg": 8.0}}],
        },
    },
    "sweep": {
        "summary": "Sweep: a bench run over a grid of shaft inertia x throttle (members: GET /api/runs/{id}/members)",
        "value": {
            "kind": "sweep",
            "base": {"kind": "bench", "duration_s": 5, "throttle": {"type": "constant", "value_deg": 5}},
            "grid": {"plant.shaft.inertia_kgm2": [0.1, 0.155, 0.2], "throttle.value_deg": [3, 5, 8]},
        },
    },
}

_RUN_CONFIG_BODY = {
    "requestBody": {
        "required": True,
        "description": "A run config document of any kind (``kind`` selects it).",
        "content": {"application/json": {"schema": {"$ref": "#/components/schemas/RunConfig"}, "examples": RUN_EXAMPLES}},
    }
}


@router.post(
    "",
    status_code=201,
    openapi_extra=_RUN_CONFIG_BODY,
    responses={
        201: {"headers": {"Location": {"description": "the new run's URL", "schema": {"type": "string"}}}},
        422: {},
        409: {},
        503: {},
    },
    dependencies=[require("engineer", audit="run.create", quota=("active_runs", "stored_bytes"))],
)
async def create_run(request: Request, response: Response, service: Service) -> S.RunCreated:
    """Store a run and start it; returns at once (status ``queued`` or ``running``) with its ``Location``."""
    doc = await json_document(request)
    created = await run_in_threadpool(service.creation.create, doc)
    response.headers["Location"] = created.url
    return created


class _JSON(Response):
    media_type = "application/json"


@router.get("", response_model=S.RunList, dependencies=[require("viewer")])
async def list_runs(
    service: Service,
    kind: Annotated[str | None, Query(max_length=32)] = None,
    status: S.RunStatusName | None = None,
    created_after: datetime | None = None,
    created_before: datetime | None = None,
    q: Annotated[str | None, Query(max_length=200, description="free text matched in label and notes")] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=10_000_000)] = 0,
    sort: S.SortKey = "-created_at",
    cursor: Annotated[str | None, Query(max_length=400, description="next_cursor of the previous page")] = None,
) -> Response:
    """Shared run history: pages by offset, or after the previous page's next_cursor (flat however deep)."""
    query = ListQuery(kind, status, created_after, created_before, q, limit, offset, sort, cursor)
    return _JSON(await service.history.list_json(query))


@router.get("/{run_id}", response_model=S.RunPublic, responses={404: {}}, dependencies=[require("viewer")])
async def get_run(run_id: str, service: Service) -> Response:
    return _JSON(await service.history.get_json(run_id))


@router.patch("/{run_id}", responses={404: {}}, dependencies=[require("engineer", audit="run.annotate", owner=True)])
def annotate_run(run_id: str, update: S.RunUpdate, service: Service) -> S.RunPublic:
    return service.history.annotate(run_id, update)


@router.delete(
    "/{run_id}", status_code=204, responses={404: {}, 409: {}}, dependencies=[require("engineer", audit="run.delete", owner=True)]
)
def delete_run(run_id: str, service: Service) -> Response:
    service.history.delete(run_id)
    return Response(status_code=204)


@router.post(
    "/{run_id}/cancel",
    status_code=202,
    responses={404: {}, 409: {}},
    dependencies=[require("engineer", audit="run.cancel", owner=True)],
)
def cancel_run(
    run_id: str,
    service: Service,
    x_lease_token: Annotated[str | None, Header(alias="X-Lease-Token", max_length=200)] = None,
) -> S.RunStatusPublic:
    """Cancel a queued or running run (a live session ends as ``cancelled``); idempotent: a cancelled run
    answers ``cancelled``.  A run that ended otherwise is a 409 naming ``status``.  A live session whose
    lease is held needs its token (``X-Lease-Token``), as for ``/stop``: a 409 naming it otherwise."""
    return service.sessions.cancel(run_id, x_lease_token)


@router.post(
    "/{run_id}/rerun",
    status_code=201,
    responses={
        201: {"headers": {"Location": {"description": "the new run's URL", "schema": {"type": "string"}}}},
        404: {},
        409: {},
        422: {},
        503: {},
    },
    dependencies=[require("engineer", audit="run.rerun", quota=("active_runs", "stored_bytes"))],
)
async def rerun_run(run_id: str, request: Request, response: Response, service: Service) -> S.RunCreated:
    """A new run with the run's config (and seed) under its current label; takes no body (a body is a 422)."""
    raw = await request.body()
    if raw.strip() and raw.strip() != b"{}":
        raise Unprocessable(
            "a rerun takes no body: it repeats the stored config; POST /api/runs for a changed one", field="<body>"
        )
    created = await run_in_threadpool(service.creation.rerun, run_id)
    response.headers["Location"] = created.url
    return created


@router.get("/{run_id}/signals", responses={404: {}}, dependencies=[require("viewer")])
def get_signals(
    run_id: str,
    service: Service,
    channels: Annotated[str | None, Query(max_length=2000, description="comma-separated channel names; default all")] = None,
    t0: Annotated[float | None, Query(ge=-1e9, le=1e9, description="window start [s]")] = None,
    t1: Annotated[float | None, Query(ge=-1e9, le=1e9, description="window end [s]")] = None,
    max_points: Annotated[int | None, Query(ge=10, le=1_000_000)] = None,
) -> S.SignalsPublic:
    """Chosen channels over a window, min/max-decimated so peaks survive."""
    return service.signals.window(run_id, channels=channels, t0=t0, t1=t1, max_points=max_points)


async def _export(
    request: Request, produce: Callable[[str], tuple[str, Iterator[bytes]]], run_id: str, media_type: str
) -> StreamingResponse:
    """A signal export whose file reading and chunk encoding run on the exports' own threads (``app.state.export_threads``)."""
    limiter = request.app.state.export_threads
    name, body = await anyio.to_thread.run_sync(produce, run_id, limiter=limiter)

    async def chunks() -> AsyncIterator[bytes]:
        while (chunk := await anyio.to_thread.run_sync(next, body, None, limiter=limiter)) is not None:
            yield chunk

    return StreamingResponse(chunks(), media_type=media_type, headers={"Content-Disposition": f'attachment; filename="{name}"'})


@router.get(
    "/{run_id}/export.csv",
    response_class=StreamingResponse,
    responses={200: {"content": {"text/csv": {}}}, 404: {}, 409: {}},
    dependencies=[require("viewer")],
)
async def export_csv(run_id: str, service: Service, request: Request) -> StreamingResponse:
    return await _export(request, service.signals.export_csv, run_id, "text/csv")


@router.get(
    "/{run_id}/export.parquet",
    response_class=StreamingResponse,
    responses={200: {"content": {"application/vnd.apache.parquet": {}}}, 404: {}, 409: {}},
    dependencies=[require("viewer")],
)
async def export_parquet(run_id: str, service: Service, request: Request) -> StreamingResponse:
    return await _export(request, service.signals.export_parquet, run_id, "application/vnd.apache.parquet")


@router.get(
    "/{run_id}/points.csv",
    response_class=Response,
    responses={200: {"content": {"text/csv": {}}}, 404: {}, 409: {}},
    dependencies=[require("viewer")],
)
def export_points_csv(run_id: str, service: Service) -> Response:
    """A sequence run's stationary-point table as CSV (one row per point; each channel's mean and std)."""
    name, body = service.signals.export_points_csv(run_id)
    return Response(body, media_type="text/csv", headers={"Content-Disposition": f'attachment; filename="{name}"'})


@router.get(
    "/{run_id}/points.parquet",
    response_class=Response,
    responses={200: {"content": {"application/vnd.apache.parquet": {}}}, 404: {}, 409: {}},
    dependencies=[require("viewer")],
)
def export_points_parquet(run_id: str, service: Service) -> Response:
    """A sequence run's stationary-point table as Parquet (units as field metadata)."""
    name, body = service.signals.export_points_parquet(run_id)
    return Response(
        body, media_type="application/vnd.apache.parquet", headers={"Content-Disposition": f'attachment; filename="{name}"'}
    )
