"""Live-session control: lease, commands, stop and emergency stop."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Header, Response

from server import schemas as S
from server.routes import get_service
from server.services import RunService

router = APIRouter(prefix="/api/runs", tags=["live"])
Service = Annotated[RunService, Depends(get_service)]
LeaseToken = Annotated[str | None, Header(alias="X-Lease-Token", max_length=200)]
_ERR: dict[int | str, dict[str, Any]] = {404: {}, 409: {}}


@router.post("/{run_id}/lease", responses=_ERR)
def take_lease(run_id: str, service: Service, x_lease_token: LeaseToken = None) -> S.LeasePublic:
    """Take the control lease, or renew it by sending the current token."""
    return service.lease(run_id, x_lease_token)


@router.delete("/{run_id}/lease", status_code=204, responses=_ERR)
def release_lease(run_id: str, service: Service, x_lease_token: LeaseToken = None) -> Response:
    service.release(run_id, x_lease_token)
    return Response(status_code=204)


@router.post("/{run_id}/commands", responses=_ERR)
def send_command(run_id: str, cmd: S.LiveCommandIn, service: Service, x_lease_token: LeaseToken = None) -> S.DemandPublic:
    """Change throttle, dyno mode, speed setpoint or load torque (needs the lease)."""
    return service.command(run_id, x_lease_token, cmd)


@router.post("/{run_id}/stop", status_code=202, responses=_ERR)
def stop_session(run_id: str, service: Service, x_lease_token: LeaseToken = None) -> S.RunStatusPublic:
    """End the session normally (needs the lease if one is held)."""
    return service.stop(run_id, x_lease_token, emergency=False)


@router.post("/{run_id}/estop", status_code=202, responses=_ERR)
def emergency_stop(run_id: str, service: Service) -> S.RunStatusPublic:
    """Emergency stop: throttle closed and fuel cut at once; allowed to any client."""
    return service.stop(run_id, None, emergency=True)
