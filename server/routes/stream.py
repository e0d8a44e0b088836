"""WebSocket ``/api/runs/{id}/stream``: decimated frames, events and the end of an active run.

Messages: ``{"type": "hello", "run_id", "status", "units"}`` once, then ``frame``
(``seq``, ``dropped``, ``t``, ``channels``, ``status``, ``progress``), ``event`` and finally
``{"type": "end", "status"}``.  A finished run gets ``hello`` and ``end`` at once; clients
backfill over ``GET /api/runs/{id}/signals``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from starlette.concurrency import run_in_threadpool

from engine_core.plant.layout import CHANNEL_UNITS, CHANNELS
from server.errors import ApiError
from server.services import RunService

router = APIRouter()


@router.websocket("/api/runs/{run_id}/stream")
async def stream(websocket: WebSocket, run_id: str, channels: str | None = None) -> None:
    service: RunService = websocket.app.state.service
    await websocket.accept()
    names = [n for n, _ in CHANNELS if n != "time_s"]
    if channels:
        names = [c.strip() for c in channels.split(",") if c.strip() and c.strip() != "time_s"]
        unknown = [n for n in names if n not in CHANNEL_UNITS]
        if unknown:
            await _error_close(websocket, 422, "invalid_request", f"unknown channel(s) {', '.join(unknown)}", "channels")
            return
    hub = service.hub
    sub = hub.subscribe(run_id, tuple(names) if channels else None)
    try:
        if sub is None:
            try:
                run = await run_in_threadpool(service.get, run_id)
            except ApiError as exc:
                await _error_close(websocket, exc.status, exc.code, exc.message, exc.field)
                return
            hello = {"type": "hello", "run_id": run_id, "status": run.status, "units": _units(names)}
            await websocket.send_text(json.dumps(hello))
            await websocket.send_text(json.dumps({"type": "end", "status": run.status}))
            await websocket.close()
            return
        await websocket.send_text(json.dumps({"type": "hello", "run_id": run_id, "status": "running", "units": _units(names)}))
        receiver = asyncio.create_task(_drain(websocket))
        try:
            while not receiver.done():
                getter = asyncio.ensure_future(sub.get())
                done, _ = await asyncio.wait({getter, receiver}, return_when=asyncio.FIRST_COMPLETED)
                if getter not in done:
                    getter.cancel()
                    break
                text = getter.result()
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
            receiver.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await receiver
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        if sub is not None:
            hub.unsubscribe(run_id, sub)


async def _drain(websocket: WebSocket) -> None:
    """Read (and ignore) client messages until it disconnects."""
    with contextlib.suppress(WebSocketDisconnect, RuntimeError):
        while True:
            msg = await websocket.receive()
            if msg.get("type") == "websocket.disconnect":
                return


async def _error_close(websocket: WebSocket, status: int, code: str, message: str, field: str | None) -> None:
    body = {"type": "error", "error": {"status": status, "code": code, "message": message, "field": field}}
    await websocket.send_text(json.dumps(body))
    await websocket.close(code=4000 + status)


def _units(names: list[str]) -> dict[str, str]:
    return {"time_s": "s", **{n: CHANNEL_UNITS[n] for n in names}}
