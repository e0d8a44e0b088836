"""Response models of the sweep endpoints (``GET /api/runs/{id}/members``)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field

MemberStatus = Literal["queued", "succeeded", "failed", "cancelled", "tripped"]


class SweepMemberPublic(BaseModel):
    index: int = Field(description="member number, 0-based, in grid / sample order")
    inputs: dict[str, Any] = Field(description="the varied fields' values (dotted paths of the base run document)")
    status: MemberStatus
    reason: str
    metrics: dict[str, float] = Field(description="numeric results of the member (dotted names, units in the names)")
    wall_s: float | None = Field(description="wall time the member took on its worker [s]")
    run_id: str | None = Field(description="the member's own run (with signals), when the sweep keeps signals")


class SweepMemberList(BaseModel):
    sweep_id: str
    items: list[SweepMemberPublic]
    total: int
    limit: int
    offset: int
