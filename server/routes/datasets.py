"""``/api/datasets``: upload, run-to-dataset, list, get, map, delete, export; run exports as MDF4 / .mat."""

from __future__ import annotations

import json
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, Query, Request, Response
from fastapi.responses import StreamingResponse
from pydantic import TypeAdapter, ValidationError
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile

from engine_core import ChannelMapping
from server import dataset_schemas as D
from server.datasets import DatasetService, export_channels
from server.errors import Unprocessable
from server.permissions import require

router = APIRouter(tags=["datasets"])


async def get_datasets(request: Request) -> DatasetService:
    service: DatasetService = request.app.state.datasets
    return service


Datasets = Annotated[DatasetService, Depends(get_datasets)]
_UNITS = TypeAdapter(dict[str, str])


def _json_field(raw: str | None, field: str) -> Any:
    if raw is None or raw == "":
        return None
    try:
        return json.loads(raw)
    except ValueError as exc:
        raise Unprocessable(f"not valid JSON: {exc}", field=field) from exc


def _mapping(raw: str | None) -> ChannelMapping | None:
    doc = _json_field(raw, "mapping")
    if doc is None:
        return None
    try:
        return ChannelMapping.model_validate(doc)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err["loc"])
        raise Unprocessable(err["msg"], field="mapping" + (f".{loc}" if loc else "")) from exc


def _upload_body() -> dict[str, Any]:
    """OpenAPI of the multipart upload (the route parses the form itself, after its permission check)."""
    fields = D.DatasetUploadForm.model_json_schema()
    properties = {
        "file": {"type": "string", "format": "binary", "description": "CSV (.csv), Parquet (.parquet) or ASAM MDF4 (.mf4)"}
    }
    schema = {"type": "object", "required": ["file"], "properties": {**properties, **fields["properties"]}}
    return {"requestBody": {"required": True, "content": {"multipart/form-data": {"schema": schema}}}}


@router.post(
    "/api/datasets",
    status_code=201,
    responses={
        201: {"headers": {"Location": {"description": "the new dataset's URL", "schema": {"type": "string"}}}},
        422: {},
        413: {},
        429: {},
    },
    openapi_extra=_upload_body(),
    dependencies=[require("engineer", audit="dataset.create", quota=("stored_bytes",))],
)
async def upload_dataset(request: Request, response: Response, service: Datasets) -> D.DatasetPublic:
    """Upload a measurement file (multipart/form-data); a bad file is a 422 naming the problem and nothing is stored.
    The new dataset's URL is in ``Location``.

    The form is read here, after the permission and quota checks: a caller who may not upload is
    refused before a byte of the body is read.
    """
    async with request.form(max_files=1, max_fields=len(D.DatasetUploadForm.model_fields)) as form:
        file = form.get("file")
        if not isinstance(file, UploadFile):
            raise Unprocessable("a multipart file part named 'file' is required", field="file")
        fields = {k: v for k, v in form.multi_items() if k != "file" and isinstance(v, str) and v != ""}
        try:
            meta = D.DatasetUploadForm.model_validate(fields)
        except ValidationError as exc:
            err = exc.errors()[0]
            raise Unprocessable(str(err["msg"]), field=".".join(str(p) for p in err["loc"]) or "form") from exc
        try:
            unit_map = _UNITS.validate_python(_json_field(meta.units, "units")) if meta.units else None
        except ValidationError as exc:
            raise Unprocessable("units must be a JSON object of column name to unit text", field="units") from exc
        created = await run_in_threadpool(
            service.upload,
            file.file,
            file.filename or "",
            name=meta.name,
            notes=meta.notes,
            time_column=meta.time_column,
            sample_time_s=meta.sample_time_s,
            units=unit_map,
            mapping=_mapping(meta.mapping),
        )
    response.headers["Location"] = created.url
    return created


@router.post(
    "/api/datasets/from-run",
    status_code=201,
    responses={
        201: {"headers": {"Location": {"description": "the new dataset's URL", "schema": {"type": "string"}}}},
        404: {},
        409: {},
        422: {},
    },
    dependencies=[require("engineer", audit="dataset.create", quota=("stored_bytes",))],
)
def dataset_from_run(req: D.DatasetFromRun, response: Response, service: Datasets) -> D.DatasetPublic:
    """Turn a finished run in the history into a dataset; its URL in ``Location``."""
    created = service.from_run(req)
    response.headers["Location"] = created.url
    return created


@router.get("/api/datasets", dependencies=[require("viewer")])
def list_datasets(
    service: Datasets,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=10_000_000)] = 0,
    cursor: Annotated[str | None, Query(max_length=400, description="next_cursor of the previous page")] = None,
) -> D.DatasetList:
    """Datasets, newest first: pages by offset, or after the previous page's next_cursor (flat however deep)."""
    return service.list(limit=limit, offset=offset, cursor=cursor)


@router.get("/api/datasets/{dataset_id}", responses={404: {}}, dependencies=[require("viewer")])
def get_dataset(dataset_id: str, service: Datasets) -> D.DatasetPublic:
    return service.get(dataset_id)


@router.get("/api/datasets/{dataset_id}/signals", responses={404: {}}, dependencies=[require("viewer")])
def dataset_signals(
    dataset_id: str,
    service: Datasets,
    channels: Annotated[str | None, Query(max_length=2000, description="comma-separated channel names; default all")] = None,
    max_points: Annotated[int | None, Query(ge=10, le=1_000_000)] = None,
) -> D.DatasetSignals:
    """Chosen channels (default every one), min/max-decimated to about ``max_points`` so peaks survive (for preview plots).

    As for a run's signals, at most ``signals_max_points`` per channel whatever is asked (default
    ``signals_default_max_points``): the response and its memory stay bounded; its ``max_points``
    says what was applied.
    """
    return service.signals(dataset_id, channels=channels, max_points=max_points)


@router.patch(
    "/api/datasets/{dataset_id}",
    responses={404: {}, 422: {}},
    dependencies=[require("engineer", audit="dataset.update", owner=True)],
)
def update_dataset(dataset_id: str, update: D.DatasetUpdate, service: Datasets) -> D.DatasetPublic:
    """Rename, annotate or (re)map a dataset's channels."""
    return service.update(dataset_id, update)


@router.delete(
    "/api/datasets/{dataset_id}",
    status_code=204,
    responses={404: {}},
    dependencies=[require("engineer", audit="dataset.delete", owner=True)],
)
def delete_dataset(dataset_id: str, service: Datasets) -> Response:
    """Soft delete: gone from every dataset endpoint; an admin can restore it within the retention period."""
    service.delete(dataset_id)
    return Response(status_code=204)


def _download(name: str, media: str, body: Any) -> Response:
    headers = {"Content-Disposition": f'attachment; filename="{name}"'}
    if isinstance(body, bytes):
        return Response(body, media_type=media, headers=headers)
    return StreamingResponse(body, media_type=media, headers=headers)


@router.get(
    "/api/datasets/{dataset_id}/export.{fmt}",
    response_class=Response,
    responses={404: {}, 422: {}},
    dependencies=[require("viewer")],
)
def export_dataset(dataset_id: str, fmt: Literal["csv", "parquet", "mf4", "mat"], service: Datasets) -> Response:
    """A dataset as CSV (units in the header), Parquet, MDF4 or MATLAB .mat."""
    return _download(*service.export(dataset_id, fmt))


@router.get(
    "/api/runs/{run_id}/export.mf4", response_class=Response, responses={404: {}, 409: {}}, dependencies=[require("viewer")]
)
def export_run_mf4(run_id: str, service: Datasets) -> Response:
    """A finished run's signals as ASAM MDF4, with units and the run config (JSON) in the header comment."""
    return _export_run(run_id, "mf4", service)


@router.get(
    "/api/runs/{run_id}/export.mat", response_class=Response, responses={404: {}, 409: {}}, dependencies=[require("viewer")]
)
def export_run_mat(run_id: str, service: Datasets) -> Response:
    """A finished run's signals as MATLAB .mat: column vectors, a units struct and the metadata as JSON text."""
    return _export_run(run_id, "mat", service)


def _export_run(run_id: str, fmt: str, service: DatasetService) -> Response:
    row, data = service.runs.signals.finished_signals(run_id)
    from server.storage import channel_units

    names = ["time_s", *[n for n in data if n != "time_s"]]
    channels = {n: data[n] for n in names}
    meta = json.dumps({"run_id": row.id, "kind": row.kind, "config": row.config, "code_version": row.code_version})
    return _download(*export_channels(f"enginebench-{row.kind}-{row.id}", channels, channel_units(names), meta, fmt))
