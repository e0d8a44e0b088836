"""The FastAPI app factory and the server entry point.

:func:`create_app` builds everything from a :class:`~server.settings.Settings` (no
import-time singletons); the lifespan starts the stream hub, marks runs a previous
process left active as ``interrupted``, starts the worker pool (which warms the
simulator up) and stops it all in reverse order.  :func:`run` is what ``enginebench
serve`` calls.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

import pydantic
from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi_offline import FastAPIOffline
from starlette.concurrency import run_in_threadpool
from starlette.types import ASGIApp, Message, Receive, Scope, Send

import engine_core
from engine_core.config import RunConfig
from server.db import Database
from server.errors import error_response, install_error_handlers
from server.hub import StreamHub
from server.jobs import JobRunner
from server.live import LiveManager
from server.origin import OriginGuard
from server.routes import live, meta, models, runs, static, stream
from server.schemas import ErrorResponse
from server.services import RunService
from server.settings import Settings

log = logging.getLogger(__name__)

#: The OpenAPI description: what /docs cannot list by itself (the WebSocket stream, the error body).
API_DESCRIPTION = """Virtual engine / dynamometer test bench: runs, live sessions, signals, models.

**Errors.** Every error has the body `{"error": {"status", "code", "message", "field"}}`; `field`
is the dotted path of the offending input and `message` gives its allowed range.

**Streaming.** `WS /api/runs/{run_id}/stream?channels=a,b` (optional channel list; default all)
sends JSON text messages:

* `{"type": "hello", "run_id", "status", "units": {channel: unit}}` first;
* `{"type": "frame", "seq", "t": [s], "channels": {name: [values]}, "progress": 0-1, "status", "dropped"}`
  at up to `stream_max_frame_rate_hz`, decimated to `stream_sample_rate_hz` (see `GET /api/meta`);
  `dropped` counts frames a slow client missed;
* `{"type": "event", "time_s", "kind", "message"}`: limit episodes (`overspeed_warning`, `trip`,
  `current_clamp`, `voltage_clamp`, `fuel_cut`), operator `command`s, `emergency_stop`, `unattended_stop`;
* `{"type": "end", "status"}` last; a finished run sends `hello` and `end` at once;
* `{"type": "error", "error": {...}}` and close code 4000 + status for a bad request.

**Codes in channels.** `dyno_mode`: 0 off, 1 speed control, 2 torque control. `flags`: bit mask,
1 overspeed warning, 2 voltage clamp, 4 current clamp, 8 fuel cut, 16 trip.
"""

#: GIL switch interval of the server process [s] (CPython's default is 5 ms).
GIL_SWITCH_INTERVAL_S = 0.001


class BodyLimit:
    """ASGI middleware: refuse request bodies over ``max_bytes`` with 413 (declared or streamed)."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        def too_big(scope: Scope, receive: Receive, send: Send) -> Any:  # built only when sent
            return error_response(413, "payload_too_large", f"the request body exceeds {self.max_bytes} bytes", None)(
                scope, receive, send
            )

        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = 0
                if declared > self.max_bytes:
                    await too_big(scope, receive, send)
                    return
        chunks: list[bytes] = []
        size = 0
        more = True
        while more:
            msg = await receive()
            if msg["type"] != "http.request":
                break
            body = msg.get("body", b"")
            size += len(body)
            if size > self.max_bytes:
                await too_big(scope, receive, send)
                return
            chunks.append(body)
            more = msg.get("more_body", False)
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": b"".join(chunks), "more_body": False}
            return await receive()

        await self.app(scope, replay, send)


def _openapi(app: FastAPI) -> dict[str, Any]:
    """The generated schema plus the run-config schemas of every kind (the POST /api/runs body)."""
    if app.openapi_schema:
        return app.openapi_schema
    schema = get_openapi(title=app.title, version=app.version, routes=app.routes, description=app.description)
    config_schema = pydantic.TypeAdapter(RunConfig).json_schema(ref_template="#/components/schemas/{model}")
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    for name, sub in config_schema.pop("$defs", {}).items():
        components.setdefault(name, sub)
    components["RunConfig"] = config_schema
    _document_errors(schema)
    app.openapi_schema = schema
    return schema


_ERROR_STATUS = {
    "403": "Refused: a state change or WebSocket from a foreign browser Origin",
    "404": "Not found: no run or model with that id",
    "409": "Conflict: the run is not in a state that allows this (finished, not live, lease held by another client)",
    "413": "The request body is larger than max_body_bytes",
    "422": "Invalid input: the message names the field and its allowed range",
    "503": "The job queue is full; retry later",
}


def _document_errors(schema: dict[str, Any]) -> None:
    """Give every error response the real body (:class:`~server.schemas.ErrorResponse`), not
    FastAPI's default ``{"detail": [...]}``, and list the guard's 403 and the body limit's 413."""
    components = schema["components"]["schemas"]
    for name in ("HTTPValidationError", "ValidationError"):
        components.pop(name, None)
    error_schema = pydantic.TypeAdapter(ErrorResponse).json_schema(ref_template="#/components/schemas/{model}")
    for name, sub in error_schema.pop("$defs", {}).items():
        components[name] = sub
    components["ErrorResponse"] = error_schema
    body = {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorResponse"}}}
    for ops in schema.get("paths", {}).values():
        for method, op in ops.items():
            responses = op.setdefault("responses", {})
            if method in ("post", "put", "patch", "delete"):
                responses.setdefault("403", {})
                if "requestBody" in op:
                    responses.setdefault("413", {})
            for status in list(responses):
                if status in _ERROR_STATUS:
                    responses[status] = {"description": _ERROR_STATUS[status], "content": body}


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the app: database, hub, job runner, live manager, routes, error handlers, web UI."""
    settings = settings or Settings()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    settings.signals_dir.mkdir(parents=True, exist_ok=True)
    db = Database(settings.resolved_database_url)
    hub = StreamHub(
        frame_rate_hz=settings.stream_max_frame_rate_hz,
        queue_frames=settings.stream_queue_frames,
        max_age_s=settings.stream_max_frame_age_s,
    )
    jobs = JobRunner(settings, db, hub)
    live_manager = LiveManager(settings, db, hub)
    service = RunService(settings, db, hub, jobs, live_manager)

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        # Threads that release the GIL around I/O (a POST's SQLite write, the job dispatcher) wait up
        # to one switch interval to get it back from the busy event loop; 1 ms instead of 5 ms.
        sys.setswitchinterval(min(sys.getswitchinterval(), GIL_SWITCH_INTERVAL_S))
        n = await run_in_threadpool(db.mark_interrupted)
        if n:
            log.warning("marked %d run(s) left active by a previous server as interrupted", n)
        hub.start()
        jobs.start()
        try:
            yield
        finally:
            await run_in_threadpool(live_manager.stop_all)
            await run_in_threadpool(jobs.shutdown)
            await hub.stop()
            db.dispose()

    app = FastAPIOffline(  # /docs with its assets served here: the bench network is offline
        favicon_url="/favicon.ico",
        redoc_url=None,  # ReDoc fetches its logo from cdn.redoc.ly whatever it is told; Swagger UI at /docs does not
        swagger_ui_parameters={"validatorUrl": None},  # no badge fetched from validator.swagger.io
        title="EngineBench",
        version=engine_core.__version__,
        description=API_DESCRIPTION,
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.service = service
    install_error_handlers(app)
    for module in (meta, runs, live, models, stream, static):
        app.include_router(module.router)
    static.mount_web(app)
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes)
    app.add_middleware(OriginGuard, allowed_origins=tuple(settings.allowed_origins))
    app.openapi = lambda: _openapi(app)  # type: ignore[method-assign]
    return app


def run(settings: Settings | None = None) -> None:
    """Serve the app with uvicorn on ``settings.host:settings.port`` (blocks until stopped)."""
    import uvicorn

    settings = settings or Settings()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level="info", ws="websockets-sansio")


def factory() -> FastAPI:
    """``uvicorn --factory server.app:factory``: settings from ``ENGINEBENCH_*`` variables."""
    return create_app(Settings())
