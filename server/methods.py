"""Wrong method on an API path: 405 with ``Allow``, not the web UI's 404.

The web UI is mounted at ``/`` and matches every path, so Starlette's own 405 (a route that
matched the path but not the method) never happens.  :func:`install_method_fallback` adds,
after every API route and before the web mount, one route that takes any ``/api/...``
request no other route took: if some route matches the path it answers 405 naming the
methods those routes allow, else 404.
"""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from starlette.routing import Match, Mount

from server.errors import error_response
from server.permissions import public

ALL_METHODS = ["GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"]


def allowed_methods(app: FastAPI, scope: dict[str, object]) -> set[str]:
    """Methods some route of the app (the fallback and mounts excluded) fully matches at ``scope``'s path."""
    routes = [r for r in app.router.routes if getattr(r, "name", None) != "api_method_fallback" and not isinstance(r, Mount)]
    methods: set[str] = set()
    for method in ALL_METHODS:
        probe = {**scope, "type": "http", "method": method}
        if any(route.matches(probe)[0] is Match.FULL for route in routes):
            methods.add(method)
    return methods


def install_method_fallback(app: FastAPI) -> None:
    """Add the fallback route; call after every API router is included, before the web mount."""

    @app.api_route(
        "/api/{rest:path}", methods=ALL_METHODS, include_in_schema=False, name="api_method_fallback", dependencies=[public()]
    )
    async def api_method_fallback(request: Request) -> JSONResponse:
        allowed = allowed_methods(app, dict(request.scope))
        if not allowed:
            return error_response(404, "not_found", f"no API endpoint at {request.url.path}", None)
        allow = ", ".join(sorted(allowed))
        resp = error_response(
            405, "method_not_allowed", f"{request.method} is not allowed on {request.url.path}; allowed: {allow}", None
        )
        resp.headers["Allow"] = allow
        return resp
