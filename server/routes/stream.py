"""WebSocket ``/api/runs/{id}/stream``: decimated frames, events and the end of an active run.

Messages: ``{"type": "hello", "run_id", "status", "units"}`` once, then ``frame``
(``seq``, ``dropped``, ``t``, ``channels``, ``status``, ``progress``), ``event`` and finally
``{"type": "end", "status"}``.  A finished run gets ``hello`` and ``end`` at once; clients
backfill over ``GET /api/runs/{id}/signals``.

Bad input (an unknown channel, an unknown query parameter, an unknown run) is refused after the
socket is accepted: one ``error`` message with the REST error body, then close code 4000 + its
HTTP status (4422, 4404) with the message as the close reason.

A stream outlives no credential: while it is open its caller's credentials are checked again
every ``stream_auth_check_s`` (default 2 s), and a revoked token, an ended session (logout)
or a removed user closes it with an ``error`` message and code 4401.  A revocation made through
this server is seen at the next check; one made by the CLI (another process) may take the
principal cache's :data:`~server.users.PRINCIPAL_CACHE_S` (5 s) longer.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import json
from collections.abc import Callable
from typing import Any, TypeVar

import anyio.to_thread
from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from engine_core import CHANNEL_UNITS, CHANNELS
from server.connlimits import stream_slot
from server.errors import ApiError, Unauthorized, a_kind, websocket_refusal
from server.permissions import authenticate, require
from server.query_params import split_channels, unknown_query
from server.services import RunService
from server.stream_messages import message as stream_message

router = APIRouter()


@router.websocket("/api/runs/{run_id}/stream", dependencies=[require("viewer"), stream_slot])
async def stream(websocket: WebSocket, run_id: str, channels: str | None = None) -> None:
    service: RunService = websocket.app.state.service
    await websocket.accept()
    bad_query = unknown_query(websocket)
    if bad_query is not None:
        await _error_close(websocket, bad_query.status, bad_query.code, bad_query.message, bad_query.field)
        return
    try:
        run = await _off_loop(websocket, service.history.get, run_id)
    except ApiError as exc:
        await _error_close(websocket, exc.status, exc.code, exc.message, exc.field)
        return
    streamed = run.kind in STREAMED_KINDS
    names = [n for n, _ in CHANNELS if n != "time_s"] if streamed else []
    if channels and not streamed:  # found in review: a cruise run's hello listed the bench channels it never sends
        await _error_close(
            websocket,
            422,
            "invalid",
            f"{a_kind(run.kind)} run streams its progress, not signals; read /api/runs/{run_id}/signals once it has ended",
            "channels",
        )
        return
    if channels:
        try:
            names = [n for n in split_channels(channels) if n != "time_s"]
        except ApiError as exc:
            await _error_close(websocket, exc.status, exc.code, exc.message, exc.field)
            return
        unknown = [n for n in names if n not in CHANNEL_UNITS]
        if unknown:
            known = ", ".join(n for n, _ in CHANNELS if n != "time_s")  # as the signals endpoints list them
            await _error_close(
                websocket, 422, "invalid", f"unknown channel(s) {', '.join(unknown)}; the stream has: {known}", "channels"
            )
            return
    hub = service.hub
    sub = hub.subscribe(run_id, tuple(names) if channels else None)
    try:
        if sub is None:
            run = await _off_loop(websocket, service.history.get, run_id)  # its status now, past the subscription
            hello = stream_message("hello", run_id=run_id, status=run.status, units=_units(names) if streamed else {})
            await websocket.send_text(json.dumps(hello))
            await websocket.send_text(json.dumps(stream_message("end", status=run.status)))
            await websocket.close()
            return
        status = (await _off_loop(websocket, service.history.get, run_id)).status  # queued or running: the stored truth
        await websocket.send_text(
            json.dumps(stream_message("hello", run_id=run_id, status=status, units=_units(names) if streamed else {}))
        )
        receiver = asyncio.create_task(_drain(websocket))
        loop = asyncio.get_running_loop()
        check_s = service.settings.stream_auth_check_s if service.settings.auth_enabled else None
        next_check = loop.time() + (check_s or 0.0)
        getter: asyncio.Future[str | None] | None = None
        try:
            while not receiver.done():
                if check_s is not None and loop.time() >= next_check:
                    refused = await _off_loop(websocket, _refused, websocket)
                    if refused is not None:
                        await _error_close(websocket, refused.status, refused.code, refused.message, refused.field)
                        return
                    next_check = loop.time() + check_s
                if getter is None:
                    getter = asyncio.ensure_future(sub.get())
                wait_s = None if check_s is None else max(0.0, next_check - loop.time())
                waiting: set[asyncio.Future[Any]] = {getter, receiver}
                done, _ = await asyncio.wait(waiting, timeout=wait_s, return_when=asyncio.FIRST_COMPLETED)
                if receiver in done and getter not in done:
                    getter.cancel()
                    break
                if getter not in done:
                    continue  # time for the credential check
                text = getter.result()
                getter = None
                if text is None:
                    break
                try:
                    await asyncio.wait_for(websocket.send_text(text), service.settings.stream_send_timeout_s)
                except TimeoutError:
                    await websocket.close(code=1008, reason="client too slow")
                    return
            if not receiver.done():
                await websocket.close()
        finally:
            if getter is not None:
                getter.cancel()
            receiver.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await receiver
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        if sub is not None:
            hub.unsubscribe(run_id, sub)


#: Run kinds whose signals stream as frames while they run (the simulator's chunks); the others stream their
#: progress and their end, and their hello lists no channels.
STREAMED_KINDS = ("bench", "live")

_T = TypeVar("_T")


async def _off_loop(websocket: WebSocket, fn: Callable[..., _T], *args: Any) -> _T:
    """``fn(*args)`` in one of the streams' own threads (``app.state.stream_threads``), not behind the API's queue."""
    result: _T = await anyio.to_thread.run_sync(functools.partial(fn, *args), limiter=websocket.app.state.stream_threads)
    return result


def _refused(websocket: WebSocket) -> ApiError | None:
    """Why the stream's credentials no longer let it watch (revoked, logged out, removed), or ``None``."""
    try:
        principal = authenticate(websocket)
    except ApiError as exc:
        return exc
    if principal is None or not principal.has("viewer"):
        return Unauthorized("the stream's credentials are no longer valid", field="Authorization")
    return None


async def _drain(websocket: WebSocket) -> None:
    """Read (and ignore) client messages until it disconnects."""
    with contextlib.suppress(WebSocketDisconnect, RuntimeError):
        while True:
            msg = await websocket.receive()
            if msg.get("type") == "websocket.disconnect":
                return


async def _error_close(websocket: WebSocket, status: int, code: str, message: str, field: str | None) -> None:
    refusal = await websocket_refusal(websocket, status, code, message, field)
    await websocket.close(code=refusal.code, reason=refusal.reason)


def _units(names: list[str]) -> dict[str, str]:
    return {"time_s": "s", **{n: CHANNEL_UNITS[n] for n in names}}
