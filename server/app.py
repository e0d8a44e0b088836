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
from http import HTTPStatus
from typing import Any

import anyio
import anyio.to_thread
import pydantic
from fastapi import Depends, FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi_offline import FastAPIOffline
from starlette.concurrency import run_in_threadpool
from starlette.types import ASGIApp, Message, Receive, Scope, Send

import engine_core
from engine_core import RunConfig
from server import audit
from server.connlimits import StreamSlots, limited_http_protocol, short_close_websocket_protocol
from server.datalock import DataDirLock
from server.datasets import DatasetService
from server.db import Database
from server.errors import Unprocessable, error_response, install_error_handlers
from server.hardening import HostGuard, JsonBodyGuard, QueryGuard, SecurityHeaders
from server.health import WriteGuard
from server.hub import StreamHub
from server.jobs import JobRunner
from server.live import LiveManager
from server.methods import install_method_fallback
from server.origin import OriginGuard
from server.permissions import Permission, iter_routes
from server.principal import ROLES
from server.query_params import refuse_unknown_query
from server.retention import Retention
from server.routes import admin, auth, datasets, live, meta, model_export, models, preview, runs, static, stream, sweeps, tuner
from server.schemas import ErrorResponse
from server.services import RunService
from server.settings import Settings
from server.stream_messages import describe
from server.users import Identity

log = logging.getLogger(__name__)

#: The OpenAPI description: what /docs cannot list by itself (the WebSocket stream, the error body).
API_DESCRIPTION = (
    """Virtual engine / dynamometer test bench: runs, live sessions, signals, models.

**Errors.** Every error has the body `{"error": {"status", "code", "message", "field"}}`; `field`
is the dotted path of the offending input and `message` gives its allowed range.

**Streaming.** `WS /api/runs/{run_id}/stream?channels=a,b` (optional channel list; default all)
sends JSON text messages:

"""
    + describe()
    + """

**Query parameters.** A query parameter an endpoint does not take is a 422 naming it and the ones it takes.

**Codes in channels.** `dyno_mode`: 0 off, 1 speed control, 2 torque control. `flags`: bit mask,
1 overspeed warning, 2 voltage clamp, 4 current clamp, 8 fuel cut, 16 trip.
"""
)

#: Room for the multipart framing and form fields around an uploaded file [bytes].
UPLOAD_FORM_OVERHEAD_BYTES = 1 << 20
#: Threads of the streams' own blocking work (the run's status at hello, the credential re-check), apart
#: from the API's, so a stream never waits behind queued requests for a thread.
STREAM_THREADS = 4
#: Threads of the live-session control routes (e-stop, stop, commands, lease, ...), apart from the API's,
#: so a safety action never queues behind exports or uploads.
CONTROL_THREADS = 2
#: Threads of the signal exports (CSV, Parquet), apart from the API's: an export of a long run takes seconds
#: of chunk encoding, which on the API's one thread queued every other request and export behind it.
EXPORT_THREADS = 2
#: GIL switch interval of the server process [s] (CPython's default is 5 ms).
GIL_SWITCH_INTERVAL_S = 0.001


class BodyLimit:
    """ASGI middleware: refuse request bodies over ``max_bytes`` with 413 (declared or streamed)."""

    def __init__(self, app: ASGIApp, max_bytes: int, upload_paths: dict[str, int] | None = None) -> None:
        self.app = app
        self.max_bytes = max_bytes
        #: Upload paths: streamed through unbuffered, refused (422, field ``file``) past their own limit.
        self.upload_paths = upload_paths or {}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        upload_limit = self.upload_paths.get(scope.get("path", "")) if scope.get("method") == "POST" else None
        if upload_limit is not None:
            await self._upload(scope, receive, send, upload_limit + UPLOAD_FORM_OVERHEAD_BYTES)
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

    async def _upload(self, scope: Scope, receive: Receive, send: Send, limit: int) -> None:
        def refuse() -> Any:
            return error_response(
                422, "invalid", f"the upload is larger than the size limit of {limit - UPLOAD_FORM_OVERHEAD_BYTES} bytes", "file"
            )

        for name, value in scope.get("headers", ()):
            if name == b"content-length" and value.isdigit() and int(value) > limit:
                await refuse()(scope, receive, send)
                return
        size = 0

        async def counted() -> Message:
            nonlocal size
            msg = await receive()
            size += len(msg.get("body", b""))
            if size > limit:
                raise Unprocessable(
                    f"the upload is larger than the size limit of {limit - UPLOAD_FORM_OVERHEAD_BYTES} bytes", field="file"
                )
            return msg

        await self.app(scope, counted, send)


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
    _document_errors(schema, {(r.path, m.lower()): r.permission for r in iter_routes(app) for m in r.methods})
    app.openapi_schema = schema
    return schema


_ERROR_STATUS = {
    "403": "Refused: the caller's role is below the endpoint's or it does not own the run or dataset, a session's "
    "state change lacks its X-CSRF-Token, or a state change or WebSocket came from a foreign browser Origin",
    "404": "Not found: no run or model with that id",
    "409": "Conflict: the run is not in a state that allows this (finished, not live, lease held by another client), or every live-session slot is taken",
    "413": "The request body is larger than max_body_bytes",
    "422": "Invalid input: the message names the field and its allowed range",
    "503": "The job queue is full, or the database is gone; retry later (Retry-After)",
    "401": "Authentication required: log in, or send Authorization: Bearer <API token>",
    "415": "The request body is not application/json",
    "429": "Over a quota or too many failed logins; retry after Retry-After seconds",
    "507": "The server's disk is full; nothing was stored",
    "400": "The Host header is not one of allowed_hosts",
}


def _document_errors(schema: dict[str, Any], permissions: dict[tuple[str, str], Permission | None]) -> None:
    """Give every error response the real body (:class:`~server.schemas.ErrorResponse`), not
    FastAPI's default ``{"detail": [...]}``; list the guard's 403, the body limit's 413 and what each
    operation's declared permission (``permissions``, by path and lower-case method) can refuse:
    401 when it needs a role, 403 when the role is above the lowest or it checks the owner, 429 with a quota."""
    components = schema["components"]["schemas"]
    for name in ("HTTPValidationError", "ValidationError"):
        components.pop(name, None)
    error_schema = pydantic.TypeAdapter(ErrorResponse).json_schema(ref_template="#/components/schemas/{model}")
    for name, sub in error_schema.pop("$defs", {}).items():
        components[name] = sub
    components["ErrorResponse"] = error_schema
    body = {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorResponse"}}}
    for path, ops in schema.get("paths", {}).items():
        for method, op in ops.items():
            responses = op.setdefault("responses", {})
            perm = permissions.get((path, method))
            if perm is not None and perm.role is not None:
                responses.setdefault("401", {})
                if perm.role != ROLES[0] or perm.owner:
                    responses.setdefault("403", {})
                if perm.quota:
                    responses.setdefault("429", {})
            if method in ("post", "put", "patch", "delete"):
                responses.setdefault("403", {})
                if "requestBody" in op:
                    responses.setdefault("413", {})
            responses.setdefault("400", {})  # every request passes the Host check ...
            responses.setdefault("422", {})  # ... and the unknown-query-parameter check
            for status in list(responses):
                if status in _ERROR_STATUS:
                    # a route's own description (not FastAPI's default, the status phrase) says it better
                    given = responses[status].get("description")
                    own = given if given and given != HTTPStatus(int(status)).phrase else None
                    responses[status] = {"description": own or _ERROR_STATUS[status], "content": body}


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the app: database, hub, job runner, live manager, routes, error handlers, web UI."""
    settings = settings or Settings()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    settings.signals_dir.mkdir(parents=True, exist_ok=True)
    db = Database(settings.resolved_database_url)
    hub_type = StreamHub
    if db.shared:  # PostgreSQL replicas relay their streams to each other
        from server.replicas import RelayedHub

        hub_type = RelayedHub
    hub = hub_type(
        frame_rate_hz=settings.stream_max_frame_rate_hz,
        queue_frames=settings.stream_queue_frames,
        max_age_s=settings.stream_max_frame_age_s,
    )
    jobs = JobRunner(settings, db, hub)
    live_manager = LiveManager(settings, db, hub)
    service = RunService(settings, db, hub, jobs, live_manager)
    service.datasets = DatasetService(settings, db, service)
    if db.shared:  # PostgreSQL: replicas share the history and claim jobs from it
        from server.replicas import ReplicaCoordinator

        service.replicas = ReplicaCoordinator(settings, db, hub, jobs, live_manager)
        service.replicas.forwarder.handler = service.sessions.serve_forwarded  # live requests other replicas forward here
    identity = Identity(
        db,
        session_ttl_s=settings.session_ttl_s,
        max_failures_per_user=settings.login_max_failed_attempts,
        max_failures_per_address=settings.login_max_address_failed_attempts,
    )
    retention = Retention(db, service.store, settings.datasets_dir)
    audit.install(db)  # each request's audit entry commits with its change
    lock = DataDirLock(settings.data_dir, address=f"{settings.host}:{settings.port}")

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        # Threads that release the GIL around I/O (a POST's SQLite write, the job dispatcher) wait up
        # to one switch interval to get it back from the busy event loop; 1 ms instead of 5 ms.
        sys.setswitchinterval(min(sys.getswitchinterval(), GIL_SWITCH_INTERVAL_S))
        # one thread by default: each one more contends for the GIL with this loop, which parses every request and
        # sends every stream frame (at 40, anyio's default, 50 busy clients held watchers to 3 frames/s)
        anyio.to_thread.current_default_thread_limiter().total_tokens = settings.api_threads
        app.state.stream_threads = anyio.CapacityLimiter(STREAM_THREADS)
        app.state.control_threads = anyio.CapacityLimiter(CONTROL_THREADS)
        app.state.export_threads = anyio.CapacityLimiter(EXPORT_THREADS)
        check_can_start(settings, identity)
        if service.replicas is None:  # SQLite: one server per data dir, so whatever is active was ours
            lock.acquire()  # (raises naming the holder); PostgreSQL replicas share the directory
            n = await run_in_threadpool(db.mark_interrupted)
            if n:
                log.warning("marked %d run(s) left active by a previous server as interrupted", n)
        hub.start()
        jobs.start()
        retention.start()
        if service.replicas is not None:
            await run_in_threadpool(service.replicas.start)
        try:
            yield
        finally:
            await run_in_threadpool(live_manager.stop_all)
            if service.replicas is not None:
                await run_in_threadpool(service.replicas.stop)
            await run_in_threadpool(jobs.shutdown)
            await hub.stop()
            retention.stop()
            db.dispose()
            lock.release()

    app = FastAPIOffline(  # /docs with its assets served here: the bench network is offline
        favicon_url="/favicon.ico",
        redoc_url=None,  # ReDoc fetches its logo from cdn.redoc.ly whatever it is told; Swagger UI at /docs does not
        swagger_ui_parameters={"validatorUrl": None},  # no badge fetched from validator.swagger.io
        title="EngineBench",
        version=engine_core.__version__,
        description=API_DESCRIPTION,
        lifespan=lifespan,
        dependencies=[Depends(refuse_unknown_query)],
    )
    app.state.settings = settings
    app.state.service = service
    app.state.datasets = service.datasets
    app.state.identity = identity
    app.state.retention = retention
    app.state.stream_slots = StreamSlots(settings.ws_max_connections, settings.ws_max_user_connections)
    install_error_handlers(app)
    for module in (meta, datasets, runs, sweeps, live, model_export, models, preview, stream, tuner, static, auth, admin):
        app.include_router(module.router)
    install_method_fallback(app)
    static.mount_web(app)
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes, upload_paths={"/api/datasets": settings.max_dataset_bytes})
    app.add_middleware(JsonBodyGuard, multipart_paths=frozenset({"/api/datasets"}))
    app.add_middleware(WriteGuard, settings=settings, db=db)
    app.add_middleware(QueryGuard)
    app.add_middleware(OriginGuard, allowed_origins=tuple(settings.allowed_origins), audit_db=db)
    app.add_middleware(HostGuard, allowed_hosts=tuple(settings.allowed_hosts))
    app.add_middleware(SecurityHeaders)
    app.openapi = lambda: _openapi(app)  # type: ignore[method-assign]
    return app


class CannotStart(RuntimeError):
    """The server must not start with these settings (the message says what to do)."""


def check_can_start(settings: Settings, identity: Identity) -> None:
    """Refuse to serve beyond loopback without authentication, or with authentication but no admin."""
    if settings.auth == "off" and not settings.binds_loopback:
        raise CannotStart(
            f"ENGINEBENCH_AUTH=off is allowed on a loopback address only, not {settings.host}; "
            "remove it (authentication is required on other addresses)"
        )
    if settings.auth_enabled and not identity.has_admin():
        raise CannotStart(
            f"authentication is required ({'bound to ' + settings.host if not settings.binds_loopback else 'auth=on'}) "
            f"but there is no admin account; create one with:\n  enginebench users add NAME --role admin "
            f"--data-dir {settings.data_dir}"
        )


def run(settings: Settings | None = None) -> None:
    """Serve the app with uvicorn on ``settings.host:settings.port`` (blocks until stopped)."""
    import uvicorn

    settings = settings or Settings()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    uvicorn.run(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        log_level="info",
        ws=short_close_websocket_protocol(),
        http=limited_http_protocol(settings.max_incomplete_connections, settings.header_timeout_s, settings.max_header_bytes),
        limit_concurrency=settings.max_connections,
        timeout_keep_alive=5,
        # uvicorn believes X-Forwarded-For from 127.0.0.1 by default: any local process could then
        # pick the address the login throttle and the audit log see
        proxy_headers=bool(settings.trusted_proxy_ips),
        forwarded_allow_ips=settings.trusted_proxy_ips or None,
    )


def factory() -> FastAPI:
    """``uvicorn --factory server.app:factory``: settings from ``ENGINEBENCH_*`` variables."""
    return create_app(Settings())
