"""Domain errors and their one mapping to HTTP (and to a WebSocket's close).

Every error response has the body ``{"error": {"status", "code", "message", "field"}}``.
:func:`install_error_handlers` is the only place that turns exceptions into responses;
:func:`websocket_refusal` is how a WebSocket gets the same body before it is closed.
"""

from __future__ import annotations

import errno
import json
import logging
import sqlite3
from typing import Any

from fastapi import FastAPI, Request, WebSocket
from fastapi.exceptions import RequestValidationError, WebSocketException
from fastapi.responses import JSONResponse
from pydantic import BaseModel
from sqlalchemy.exc import OperationalError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.websockets import WebSocketState

from engine_core import ConfigError, DatasetError, DatasetTooLarge, EngineCoreError, did_you_mean

log = logging.getLogger(__name__)


async def websocket_refusal(websocket: WebSocket, status: int, code: str, message: str, field: str | None) -> WebSocketException:
    """Refuse a WebSocket: accept it if not yet, send the ``error`` message, and return the close (4000 + ``status``).

    A socket refused before its handshake completes reaches a client only as a bare HTTP 403 without
    a reason; accepted first, it gets the error body and the close code the stream documents.  Raise
    the result from a dependency (FastAPI closes with it), or close with its code and reason.
    """
    from server.stream_messages import message as stream_message  # the catalogue imports nothing of this module

    if websocket.client_state == WebSocketState.CONNECTING:
        await websocket.accept()
    body = stream_message("error", error={"status": status, "code": code, "message": message, "field": field})
    await websocket.send_text(json.dumps(body))
    return WebSocketException(code=4000 + status, reason=message.encode()[:123].decode(errors="ignore"))


class ApiError(Exception):
    """An error with an HTTP status, a stable machine code and optionally a field."""

    status = 400
    code = "bad_request"

    def __init__(self, message: str, *, field: str | None = None, retry_after_s: int | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.field = field
        self.retry_after_s = retry_after_s


class NotFound(ApiError):
    status, code = 404, "not_found"


class Conflict(ApiError):
    status, code = 409, "conflict"


def a_kind(kind: str) -> str:
    """A run kind with its article, for a message: "an identification", "a bench"."""
    return f"{'an' if kind[:1] in 'aeiou' else 'a'} {kind}"


class WrongKind(Conflict):
    """An action on a run of a kind it does not apply to: always 409 ``wrong_kind`` on field ``kind``."""

    code = "wrong_kind"

    def __init__(self, run_id: str, kind: str, wanted: str) -> None:
        super().__init__(f"run {run_id} is {a_kind(kind)} run; this applies to {wanted} runs only", field="kind")
        self.kind = kind


class Unprocessable(ApiError):
    """Every 422 has the code ``invalid``, whichever layer found the problem."""

    status, code = 422, "invalid"


class ServiceUnavailable(ApiError):
    status, code = 503, "unavailable"


class ReplicaTimeout(ApiError):
    """The server replica that runs a live session did not answer a forwarded request in time."""

    status, code = 504, "replica_timeout"


class Unauthorized(ApiError):
    status, code = 401, "unauthenticated"


class Forbidden(ApiError):
    status, code = 403, "forbidden"


class TooManyRequests(ApiError):
    status, code = 429, "quota_exceeded"


class InsufficientStorage(ApiError):
    status, code = 507, "insufficient_storage"


class SignalsDamaged(ApiError):
    """A run's signal file is missing, truncated or does not match its stored sha256."""

    status, code = 409, "signals_damaged"


def is_disk_full(exc: BaseException) -> bool:
    """``True`` for ``OSError(ENOSPC)`` and SQLite's "database or disk is full", however wrapped."""
    seen: BaseException | None = exc
    while seen is not None:
        if isinstance(seen, OSError) and seen.errno in (errno.ENOSPC, errno.EDQUOT):
            return True
        if isinstance(seen, sqlite3.OperationalError | OperationalError) and "disk is full" in str(seen):
            return True
        seen = seen.__cause__ or seen.__context__
    return False


def error_body(status: int, code: str, message: str, field: str | None = None) -> dict[str, Any]:
    """The one JSON error shape."""
    return {"error": {"status": status, "code": code, "message": message, "field": field}}


def error_response(status: int, code: str, message: str, field: str | None = None) -> JSONResponse:
    return JSONResponse(error_body(status, code, message, field), status_code=status)


_HTTP_CODES = {
    400: "bad_request",
    404: "not_found",
    405: "method_not_allowed",
    409: "conflict",
    413: "payload_too_large",
    415: "unsupported_media_type",
}


def _loc_field(loc: tuple[Any, ...] | list[Any]) -> str:
    parts = [str(p) for p in loc]
    if parts and parts[0] in ("body", "query", "path", "header", "cookie"):
        parts = parts[1:]
    return ".".join(parts) or "<root>"


def _validation_message(err: dict[str, Any]) -> str:
    msg = str(err.get("msg", "invalid value"))
    ctx = err.get("ctx") or {}
    if err.get("type") == "too_long" and isinstance(err.get("input"), str):  # a text checked after its own validator
        return f"at most {ctx.get('max_length')} characters, not {len(err['input'])}"
    bounds = [f"{k} {ctx[k]}" for k in ("ge", "gt", "le", "lt", "min_length", "max_length") if k in ctx]
    if bounds and not any(str(ctx[k]) in msg for k in ("ge", "gt", "le", "lt") if k in ctx):
        msg = f"{msg} (allowed: {', '.join(bounds)})"
    return msg


def _suggestion(request: Request, loc: tuple[Any, ...]) -> str:
    """``"; did you mean 'x'?"`` for an unknown body field at ``loc``, from the fields of the model it sits in."""
    route = request.scope.get("route")
    body = getattr(getattr(route, "body_field", None), "field_info", None)
    model = getattr(body, "annotation", None)
    if not loc or loc[0] != "body" or not (isinstance(model, type) and issubclass(model, BaseModel)):
        return ""
    for part in loc[1:-1]:
        field = model.model_fields.get(str(part)) if isinstance(part, str) else None
        inner = getattr(field, "annotation", None) if field is not None else None
        if not (isinstance(inner, type) and issubclass(inner, BaseModel)):
            if isinstance(part, int):
                continue  # an item of a list: the list's own model stands
            return ""
        model = inner
    return did_you_mean(str(loc[-1]), model.model_fields)


def install_error_handlers(app: FastAPI) -> None:
    """Register the exception-to-response mapping on ``app``."""

    @app.exception_handler(ApiError)
    async def _api_error(_: Request, exc: ApiError) -> JSONResponse:
        resp = error_response(exc.status, exc.code, exc.message, exc.field)
        if exc.retry_after_s is not None:
            resp.headers["Retry-After"] = str(exc.retry_after_s)
        return resp

    @app.exception_handler(ConfigError)
    async def _config_error(_: Request, exc: ConfigError) -> JSONResponse:
        return error_response(422, "invalid", exc.message, exc.field)

    @app.exception_handler(DatasetTooLarge)
    async def _dataset_too_large(_: Request, exc: DatasetTooLarge) -> JSONResponse:
        return error_response(413, "payload_too_large", exc.message, exc.field)

    @app.exception_handler(DatasetError)
    async def _dataset_error(_: Request, exc: DatasetError) -> JSONResponse:
        return error_response(422, "invalid", exc.message, exc.field)

    @app.exception_handler(EngineCoreError)
    async def _engine_error(_: Request, exc: EngineCoreError) -> JSONResponse:
        return error_response(422, "invalid", str(exc), None)

    @app.exception_handler(RequestValidationError)
    async def _request_validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = list(exc.errors())
        if not errors:
            return error_response(422, "invalid", "invalid request", None)
        first = errors[0]
        message = _validation_message(first)
        if first.get("type") == "extra_forbidden":
            message = "unknown field, not permitted" + _suggestion(request, tuple(first.get("loc", ())))
        return error_response(422, "invalid", message, _loc_field(first.get("loc", ())))

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        code = _HTTP_CODES.get(exc.status_code, "http_error")
        resp = error_response(exc.status_code, code, str(exc.detail), None)
        if exc.headers:
            resp.headers.update(exc.headers)
        return resp

    @app.exception_handler(OSError)
    @app.exception_handler(OperationalError)
    async def _storage_error(_: Request, exc: Exception) -> JSONResponse:
        if is_disk_full(exc):
            log.error("write failed, the disk is full: %s", exc)
            return error_response(507, "insufficient_storage", "the server's disk is full; the change was not stored", None)
        log.exception("storage error", exc_info=exc)
        return error_response(500, "internal_error", "internal server error", None)

    @app.exception_handler(Exception)
    async def _unhandled(_: Request, exc: Exception) -> JSONResponse:
        if is_disk_full(exc):
            return await _storage_error(_, exc)
        log.exception("unhandled error", exc_info=exc)
        return error_response(500, "internal_error", "internal server error", None)
