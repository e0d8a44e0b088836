"""``POST /api/preview``: the input signals a run document describes, before it runs."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Request
from starlette.concurrency import run_in_threadpool

from engine_core import InputPreview, parse_run_config, preview_inputs
from server.permissions import require
from server.routes import get_service, json_document
from server.services import RunService

router = APIRouter(prefix="/api", tags=["runs"])
Service = Annotated[RunService, Depends(get_service)]

_BODY = {
    "requestBody": {
        "required": True,
        "description": "A bench, identification or cruise run document.",
        "content": {
            "application/json": {
                "schema": {"$ref": "#/components/schemas/RunConfig"},
                "example": {"kind": "identification", "throttle_deg": 5},
            }
        },
    }
}


@router.post("/preview", openapi_extra=_BODY, responses={422: {}}, dependencies=[require("viewer", reads_only=True)])
async def preview(request: Request, service: Service) -> InputPreview:
    """Throttle and load signals of a run document (the automatic excitation amplitude resolved), decimated for drawing."""
    doc = await json_document(request)
    config = parse_run_config(doc, max_duration_s=service.settings.max_run_duration_s)
    return await run_in_threadpool(preview_inputs, config)
