"""Query parameters: unknown ones are refused (422 naming the parameter and the allowed ones), on every route;
a ``channels=a,b`` list is split in one way everywhere (:func:`split_channels`).

One app-wide dependency (:func:`refuse_unknown_query`, installed by the app factory) reads the matched
HTTP route's declared query parameters, its dependencies' included, so a misspelt ``?start_s=`` on a
route that takes ``t0`` is an error instead of a silently ignored filter.  A WebSocket route asks
:func:`unknown_query` itself once it has accepted the socket, and refuses as it refuses any other bad
input: an ``error`` message with the 422 body, then close code 4422.
"""

from __future__ import annotations

from datetime import UTC, datetime

from fastapi.dependencies import utils as dependency_utils
from fastapi.dependencies.models import Dependant
from fastapi.routing import APIRoute, APIWebSocketRoute
from starlette.requests import HTTPConnection

from server.errors import Unprocessable

_ALLOWED: dict[int, frozenset[str]] = {}


def allowed_query(route: APIRoute | APIWebSocketRoute) -> frozenset[str]:
    """The query parameter names ``route`` declares (by alias), its dependencies' included."""
    key = id(route)
    names = _ALLOWED.get(key)
    if names is None:
        fields = []
        todo: list[Dependant] = [route.dependant]
        while todo:
            dependant = todo.pop()
            fields.extend(dependant.query_params)
            todo.extend(dependant.dependencies)
        # a pydantic model declared as Query(...) stands for its fields (FastAPI's own flattening)
        flat = dependency_utils._get_flat_fields_from_params(fields)
        names = _ALLOWED[key] = frozenset(f.alias for f in flat)
    return names


def unknown_query(conn: HTTPConnection) -> Unprocessable | None:
    """The 422 (``field`` = the parameter) for the first query parameter the matched route does not declare, or ``None``."""
    route = conn.scope.get("route")
    if not isinstance(route, APIRoute | APIWebSocketRoute) or not conn.query_params:
        return None
    allowed = allowed_query(route)
    for name in conn.query_params:
        if name not in allowed:
            allowed_text = ", ".join(sorted(allowed)) if allowed else "none"
            return Unprocessable(f"unknown query parameter {name!r}; this endpoint takes: {allowed_text}", field=name)
    return None


async def refuse_unknown_query(conn: HTTPConnection) -> None:
    """Dependency: raise :func:`unknown_query`'s 422 on an HTTP request (a WebSocket route checks after accepting)."""
    if conn.scope["type"] == "http" and (refused := unknown_query(conn)) is not None:
        raise refused


def split_channels(channels: str) -> list[str]:
    """The names in a ``channels=a,b`` parameter, stripped; a 422 (``field`` channels) when it names none (``,``)."""
    names = [c.strip() for c in channels.split(",") if c.strip()]
    if not names:
        raise Unprocessable(
            f"channels {channels!r} names no channel: give a comma-separated list, or leave it out for all", field="channels"
        )
    return names


def utc_time(value: datetime | None, field: str) -> datetime | None:
    """A time filter in UTC (a time without a zone is taken as UTC, the zone runs are stored in).

    A 422 naming ``field`` for a time whose UTC form is outside the calendar (``9999-12-31T23:59:59-23:59``):
    it reached the database's conversion and was a 500.
    """
    if value is None:
        return None
    try:
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)
    except OverflowError:
        raise Unprocessable(f"{value.isoformat()} is outside the years 1-9999 in UTC", field=field) from None
