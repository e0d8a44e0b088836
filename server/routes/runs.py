"""``/api/runs``: create, list, get, annotate, cancel, rerun, delete, signals, export."""

from __future__ import annotations

import json
from datetime import datetime
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Request, Response
from fastapi.responses import StreamingResponse
from starlette.concurrency import run_in_threadpool

from server import schemas as S
from server.errors import Unprocessable
from server.routes import get_service
from server.services import ListQuery, RunService

router = APIRouter(prefix="/api/runs", tags=["runs"])
Service = Annotated[RunService, Depends(get_service)]

_RUN_CONFIG_BODY = {
    "requestBody": {
        "required": True,
        "description": "A run config document of any kind (``kind`` selects it).",
        "content": {"application/json": {"schema": {"$ref": "#/components/schemas/RunConfig"}}},
    }
}


@router.post("", status_code=201, openapi_extra=_RUN_CONFIG_BODY, responses={422: {}, 409: {}, 503: {}})
async def create_run(request: Request, response: Response, service: Service) -> S.RunCreated:
    """Store a run and start it; returns at once (status ``queued`` or ``running``) with its ``Location``."""
    raw = await request.body()
    try:
        doc: Any = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise Unprocessable(f"the body is not valid JSON: {exc}", field="<body>") from exc
    except RecursionError as exc:
        raise Unprocessable("the body nests JSON too deeply", field="<body>") from exc
    created = await run_in_threadpool(service.create, doc)
    response.headers["Location"] = created.url
    return created


class _JSON(Response):
    media_type = "application/json"


@router.get("", response_model=S.RunList)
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
) -> Response:
    """Shared run history."""
    query = ListQuery(kind, status, created_after, created_before, q, limit, offset, sort)
    return _JSON(await service.list_json(query))


@router.get("/{run_id}", response_model=S.RunPublic, responses={404: {}})
async def get_run(run_id: str, service: Service) -> Response:
    return _JSON(await service.get_json(run_id))


@router.patch("/{run_id}", responses={404: {}})
def annotate_run(run_id: str, update: S.RunUpdate, service: Service) -> S.RunPublic:
    return service.annotate(run_id, update)


@router.delete("/{run_id}", status_code=204, responses={404: {}, 409: {}})
def delete_run(run_id: str, service: Service) -> Response:
    service.delete(run_id)
    return Response(status_code=204)


@router.post("/{run_id}/cancel", status_code=202, responses={404: {}, 409: {}})
def cancel_run(run_id: str, service: Service) -> S.RunStatusPublic:
    return service.cancel(run_id)


@router.post("/{run_id}/rerun", status_code=201, responses={404: {}, 409: {}, 503: {}})
def rerun_run(run_id: str, service: Service) -> S.RunCreated:
    return service.rerun(run_id)


@router.get("/{run_id}/signals", responses={404: {}})
def get_signals(
    run_id: str,
    service: Service,
    channels: Annotated[str | None, Query(max_length=2000, description="comma-separated channel names; default all")] = None,
    t0: Annotated[float | None, Query(ge=-1e9, le=1e9, description="window start [s]")] = None,
    t1: Annotated[float | None, Query(ge=-1e9, le=1e9, description="window end [s]")] = None,
    max_points: Annotated[int | None, Query(ge=10, le=1_000_000)] = None,
) -> S.SignalsPublic:
    """Chosen channels over a window, min/max-decimated so peaks survive."""
    return service.signals(run_id, channels=channels, t0=t0, t1=t1, max_points=max_points)


@router.get(
    "/{run_id}/export.csv", response_class=StreamingResponse, responses={200: {"content": {"text/csv": {}}}, 404: {}, 409: {}}
)
def export_csv(run_id: str, service: Service) -> StreamingResponse:
    name, body = service.export_csv(run_id)
    return StreamingResponse(body, media_type="text/csv", headers={"Content-Disposition": f'attachment; filename="{name}"'})


@router.get(
    "/{run_id}/export.parquet", response_class=Response,
    responses={200: {"content": {"application/vnd.apache.parquet": {}}}, 404: {}, 409: {}},
)
def export_parquet(run_id: str, service: Service) -> Response:
    name, data = service.export_parquet(run_id)
    return Response(
        data, media_type="application/vnd.apache.parquet", headers={"Content-Disposition": f'attachment; filename="{name}"'}
    )
