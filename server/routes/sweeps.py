"""``/api/runs/{id}/members``: the member table of a sweep run."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request
from starlette.concurrency import run_in_threadpool

from server.permissions import require
from server.sweep_schemas import MemberStatus, SweepMemberList

router = APIRouter(prefix="/api/runs", tags=["sweeps"])


@router.get("/{run_id}/members", responses={404: {}, 422: {}}, dependencies=[require("viewer")])
async def list_members(
    request: Request,
    run_id: str,
    status: Annotated[MemberStatus | None, Query(description="only members with this status")] = None,
    limit: Annotated[int, Query(ge=1, le=10_000)] = 1000,
    offset: Annotated[int, Query(ge=0)] = 0,
) -> SweepMemberList:
    """A page of a sweep's members (inputs, status, key metrics, own run), in member order; open to every caller."""
    sweeps = request.app.state.service.jobs.sweeps
    result: SweepMemberList = await run_in_threadpool(sweeps.members, run_id, status=status, limit=limit, offset=offset)
    return result
