"""``/api/models``: identified models produced by runs."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Query

from server import schemas as S
from server.permissions import require
from server.routes import get_service
from server.services import RunService

router = APIRouter(prefix="/api/models", tags=["models"])
Service = Annotated[RunService, Depends(get_service)]


@router.get("", dependencies=[require("viewer")])
def list_models(
    service: Service,
    run_id: Annotated[str | None, Query(max_length=64)] = None,
    method: Literal["ss", "narx", "hw", "tf"] | None = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=10_000_000)] = 0,
    cursor: Annotated[str | None, Query(max_length=400, description="next_cursor of the previous page")] = None,
) -> S.ModelList:
    """Stored models, newest first: pages by offset, or after the previous page's next_cursor (keyset)."""
    return service.models.list_models(run_id=run_id, method=method, limit=limit, offset=offset, cursor=cursor)


@router.get("/{model_id}", responses={404: {}}, dependencies=[require("viewer")])
def get_model(model_id: str, service: Service) -> S.ModelPublic:
    return service.models.get_model(model_id)
