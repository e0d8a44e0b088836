"""Live-session control: lease, commands, stop, emergency stop, reset, alarms, limits, ramps, pause.

Every route here runs its blocking work on the control threads (``app.state.control_threads``),
apart from the API's: an emergency stop never waits behind exports or uploads queued for the API's
thread (a review measured an e-stop answered after 10.4 s behind three exports).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Annotated, Any, TypeVar

import anyio.to_thread
from fastapi import APIRouter, Depends, Header, Request, Response

from server import live_schemas as LS
from server import schemas as S
from server.permissions import require
from server.routes import get_service
from server.services import RunService

router = APIRouter(prefix="/api/runs", tags=["live"])
Service = Annotated[RunService, Depends(get_service)]
LeaseToken = Annotated[str | None, Header(alias="X-Lease-Token", max_length=200)]
_ERR: dict[int | str, dict[str, Any]] = {404: {}, 409: {}}
_T = TypeVar("_T")


async def _control(request: Request, fn: Callable[..., _T], *args: Any, **kwargs: Any) -> _T:
    """``fn(*args, **kwargs)`` on one of the control threads."""
    limiter = request.app.state.control_threads
    result: _T = await anyio.to_thread.run_sync(functools.partial(fn, *args, **kwargs), limiter=limiter)
    return result


@router.post("/{run_id}/lease", responses=_ERR, dependencies=[require("operator", audit="live.lease")])
async def take_lease(
    run_id: str, request: Request, service: Service, x_lease_token: LeaseToken = None, takeover: bool = False
) -> S.LeasePublic:
    """Take the control lease, or renew it by sending the current token (no ``takeover`` needed); a held lease
    is taken without its token only with ``takeover=true``, whoever asks (the token says who holds it): its
    holder is told, and sees a ``lease_takeover`` event."""
    return await _control(request, service.sessions.lease, run_id, x_lease_token, takeover=takeover)


@router.delete("/{run_id}/lease", status_code=204, responses=_ERR, dependencies=[require("operator", audit="live.release")])
async def release_lease(run_id: str, request: Request, service: Service, x_lease_token: LeaseToken = None) -> Response:
    """Give the lease back; idempotent: a 204 when no lease is held (with or without a token) or the session ended.

    A lease held by another client (another token, or none sent) is a 409 naming ``X-Lease-Token``."""
    await _control(request, service.sessions.release, run_id, x_lease_token)
    return Response(status_code=204)


@router.post("/{run_id}/commands", responses=_ERR, dependencies=[require("operator", audit="live.command")])
async def send_command(
    run_id: str, request: Request, cmd: S.LiveCommandIn, service: Service, x_lease_token: LeaseToken = None
) -> S.DemandPublic:
    """Change throttle, dyno mode, speed setpoint or load torque (needs the lease)."""
    return await _control(request, service.sessions.command, run_id, x_lease_token, cmd)


@router.post("/{run_id}/stop", status_code=202, responses=_ERR, dependencies=[require("operator", audit="live.stop")])
async def stop_session(run_id: str, request: Request, service: Service, x_lease_token: LeaseToken = None) -> S.RunStatusPublic:
    """End the session normally (needs the lease if one is held)."""
    return await _control(request, service.sessions.stop, run_id, x_lease_token, emergency=False)


@router.post("/{run_id}/estop", status_code=202, responses=_ERR, dependencies=[require("operator", audit="live.estop")])
async def emergency_stop(run_id: str, request: Request, service: Service, x_lease_token: LeaseToken = None) -> S.RunStatusPublic:
    """Emergency stop: throttle closed and fuel cut at once; allowed to any operator, lease or not (recorded).

    The lease token, when sent, only says who pressed it: the lease holder's console or another client."""
    return await _control(request, service.sessions.stop, run_id, x_lease_token, emergency=True)


@router.get("/{run_id}/live", responses=_ERR, dependencies=[require("viewer")])
async def live_state(run_id: str, request: Request, service: Service) -> LS.LiveStatePublic:
    """The session's state, alarms, limits, ramps, allowed command ranges and transitions (any client)."""
    return await _control(request, service.sessions.live_state, run_id)


@router.post("/{run_id}/reset", responses={**_ERR, 422: {}}, dependencies=[require("operator", audit="live.reset")])
async def reset_session(
    run_id: str, request: Request, body: LS.ResetIn, service: Service, x_lease_token: LeaseToken = None
) -> LS.LiveStatePublic:
    """From the safe state back to running; acknowledges the alarms (needs the lease, ``acknowledge: true``)."""
    return await _control(request, service.sessions.live_action, run_id, x_lease_token, "reset", body)


@router.post("/{run_id}/acknowledge", responses=_ERR, dependencies=[require("operator", audit="live.acknowledge")])
async def acknowledge_alarms(
    run_id: str, request: Request, service: Service, x_lease_token: LeaseToken = None
) -> LS.LiveStatePublic:
    """Acknowledge every open alarm (needs the lease); who and when go into the alarm list."""
    return await _control(request, service.sessions.live_action, run_id, x_lease_token, "acknowledge")


@router.post("/{run_id}/pause", responses=_ERR, dependencies=[require("operator", audit="live.pause")])
async def pause_session(run_id: str, request: Request, service: Service, x_lease_token: LeaseToken = None) -> LS.LiveStatePublic:
    """Hold a live sequence's step and its dwell clock (needs the lease); idempotent: a paused session answers
    its unchanged state.  A session without a sequence is a 409 naming ``sequence`` (as for resume)."""
    return await _control(request, service.sessions.live_action, run_id, x_lease_token, "pause")


@router.post("/{run_id}/resume", responses=_ERR, dependencies=[require("operator", audit="live.resume")])
async def resume_session(run_id: str, request: Request, service: Service, x_lease_token: LeaseToken = None) -> LS.LiveStatePublic:
    """Release a paused live sequence (needs the lease); idempotent: a running session answers its unchanged
    state.  A session without a sequence is a 409 naming ``sequence`` (as for pause)."""
    return await _control(request, service.sessions.live_action, run_id, x_lease_token, "resume")


@router.put("/{run_id}/limits", responses={**_ERR, 422: {}}, dependencies=[require("operator", audit="live.limits")])
async def set_limit(
    run_id: str, request: Request, body: LS.LimitIn, service: Service, x_lease_token: LeaseToken = None
) -> LS.LiveStatePublic:
    """Set one test limit live (needs the lease); a trip beyond the rig's limit is a 422 naming ``trip``."""
    return await _control(request, service.sessions.live_action, run_id, x_lease_token, "limit", body)


@router.put("/{run_id}/ramps", responses={**_ERR, 422: {}}, dependencies=[require("operator", audit="live.ramps")])
async def set_ramps(
    run_id: str, request: Request, body: LS.RampsIn, service: Service, x_lease_token: LeaseToken = None
) -> LS.LiveStatePublic:
    """Set the speed, torque and throttle set-point ramp rates live (needs the lease)."""
    return await _control(request, service.sessions.live_action, run_id, x_lease_token, "ramps", body)


@router.post("/{run_id}/skip", responses=_ERR, dependencies=[require("operator", audit="live.skip")])
async def skip_step(run_id: str, request: Request, service: Service, x_lease_token: LeaseToken = None) -> LS.LiveStatePublic:
    """End the present step of a live sequence now and go on with the next (needs the lease)."""
    return await _control(request, service.sessions.live_action, run_id, x_lease_token, "skip")
