"""Cross-site request guard: state-changing requests and WebSockets from foreign pages are refused.

A browser on the engineer's machine can reach the bench at ``127.0.0.1``.  Without this
guard any web page it opens could start runs, cancel them or e-stop a live session with
a plain cross-site ``POST`` (a "simple" request that needs no CORS preflight), or read
a run's stream over a WebSocket, which CORS does not cover at all.  Browsers send an
``Origin`` header with every cross-origin ``POST`` and every WebSocket handshake, so:

* a request without ``Origin`` (curl, scripts, the test suite) passes;
* a request whose ``Origin`` is this server (its host and port match the ``Host``
  header; the scheme is not compared, as a TLS proxy forwards plain http) or is listed
  in ``allowed_origins`` passes;
* any other unsafe request (not GET, HEAD or OPTIONS) or WebSocket handshake gets
  HTTP 403 with the usual error body (WebSockets are closed before they are accepted).
"""

from __future__ import annotations

from urllib.parse import urlsplit

from starlette.types import ASGIApp, Receive, Scope, Send

from server.errors import error_response

SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


def _header(scope: Scope, name: bytes) -> str | None:
    for key, value in scope.get("headers", ()):
        if key == name:
            return bytes(value).decode("latin-1")
    return None


def _netloc(origin: str) -> str:
    parts = urlsplit(origin)
    if parts.scheme not in ("http", "https") or not parts.hostname:
        return ""
    port = parts.port or (443 if parts.scheme == "https" else 80)
    return f"{parts.hostname.lower()}:{port}"


def _host_netloc(host: str, scheme: str) -> str:
    return _netloc(f"{'https' if scheme in ('https', 'wss') else 'http'}://{host}")


class OriginGuard:
    """ASGI middleware enforcing the same-origin rule above."""

    def __init__(self, app: ASGIApp, allowed_origins: tuple[str, ...] = ()) -> None:
        self.app = app
        self.allowed = frozenset(n for n in (_netloc(o) for o in allowed_origins) if n)

    def refused(self, scope: Scope) -> str | None:
        """Why ``scope`` is refused, or ``None`` if it may pass."""
        if scope["type"] not in ("http", "websocket") or (scope["type"] == "http" and scope["method"] in SAFE_METHODS):
            return None
        origin = _header(scope, b"origin")
        if origin is None:
            return None
        netloc = _netloc(origin)
        host = _header(scope, b"host") or ""
        if netloc and (netloc == _host_netloc(host, scope.get("scheme", "http")) or netloc in self.allowed):
            return None
        return (
            f"cross-origin request refused: Origin {origin!r} is not this server ({host or 'no Host header'}); "
            "list it in ENGINEBENCH_ALLOWED_ORIGINS to allow it"
        )

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        reason = self.refused(scope)
        if reason is None:
            await self.app(scope, receive, send)
        elif scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 1008, "reason": "cross-origin WebSocket refused"})
        else:
            await error_response(403, "forbidden_origin", reason, "Origin")(scope, receive, send)
