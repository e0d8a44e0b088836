"""``/api/models``: identified models produced by runs."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Query

from server import schemas as S
from server.routes import get_service
from server.services import RunService

router = APIRouter(prefix="/api/models", tags=["models"])
Service = Annotated[RunService, Depends(get_service)]


@router.get("")
def list_models(
    service: Service,
    run_id: Annotated[str | None, Query(max_length=64)] = None,
    method: Literal["ss", "narx", "hw", "tf"] | None = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=10_000_000)] = 0,
) -> S.ModelList:
    return service.list_models(run_id=run_id, method=method, limit=limit, offset=offset)


@router.get("/{model_id}", responses={404: {}})
def get_model(model_id: str, service: Service) -> S.ModelPublic:
    return service.get_model(model_id)
