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

A refusal is audited like the other 403s, as a ``refused.origin`` row (from where, the method,
path and Origin, and why; the actor is ``-``: the guard answers before any credentials are read,
and a cross-site request carries no SameSite=Strict session cookie anyway).  Anyone can send a
foreign ``Origin`` without credentials, so the rows are bounded as failed logins are: at most
:data:`AUDITED_PER_ADDRESS` per client address and :data:`AUDITED_TOTAL` in all in any
:data:`~server.throttle.THROTTLE_WINDOW_S`; refusals past either bound are refused all the same,
without a row (a flood of them would otherwise bury the real entries and fill the disk).
"""

from __future__ import annotations

import logging
import time
from urllib.parse import urlsplit

from starlette.concurrency import run_in_threadpool
from starlette.types import ASGIApp, Receive, Scope, Send

from server import audit
from server.db import Database
from server.errors import error_response
from server.throttle import THROTTLE_WINDOW_S, Throttle

log = logging.getLogger(__name__)

SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
#: Audited cross-origin refusals per client address, and from all addresses, per throttle window.
AUDITED_PER_ADDRESS = 20
AUDITED_TOTAL = 200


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

    def __init__(self, app: ASGIApp, allowed_origins: tuple[str, ...] = (), audit_db: Database | None = None) -> None:
        self.app = app
        self.allowed = frozenset(n for n in (_netloc(o) for o in allowed_origins) if n)
        self.audit_db = audit_db
        self._per_address = Throttle(AUDITED_PER_ADDRESS)
        self._total = Throttle(AUDITED_TOTAL)
        self._unaudited = 0  # refusals past the budget since the last warning
        self._warned_at: float | None = None  # monotonic time of the last warning

    def _count_unaudited(self, source: str) -> None:
        """Refusals past the audit budget leave a trace: one log warning per window, with how many."""
        self._unaudited += 1
        now = time.monotonic()
        if self._warned_at is None or now - self._warned_at >= THROTTLE_WINDOW_S:
            log.warning(
                "%d cross-origin refusal(s) past the audit budget (%d per address, %d in all per %g s) were not "
                "audited; the latest from %s",
                self._unaudited,
                AUDITED_PER_ADDRESS,
                AUDITED_TOTAL,
                THROTTLE_WINDOW_S,
                source or "an unknown address",
            )
            self._unaudited, self._warned_at = 0, now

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

    def _admit_record(self, source: str) -> bool:
        """Whether this refusal from ``source`` gets its audit row (both bounds count it in one step each)."""
        if self.audit_db is None or self._per_address.take(source):
            return False
        if self._total.take(""):
            self._per_address.give_back(source)
            return False
        return True

    def _record(self, scope: Scope, source: str, reason: str) -> None:
        """Write the refusal's ``refused.origin`` row."""
        assert self.audit_db is not None
        # the caller's path, escaped as its Origin is: a NUL, ESC or CR/LF in it reached the log raw
        path = ascii(scope["path"])[1:-1][:200] if not scope["path"].isprintable() else scope["path"][:200]
        try:
            audit.record_named(
                self.audit_db,
                "-",
                "-",
                "-",
                source,
                "refused.origin",
                path,
                method=scope.get("method", "GET") if scope["type"] == "http" else "WEBSOCKET",
                path=path,
                origin=ascii(_header(scope, b"origin") or "")[:200],  # the caller's text, escaped
                field="Origin",
                reason=reason[:300],
            )
        except Exception:
            log.exception("could not record a refused cross-origin request")  # the refusal stands

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        reason = self.refused(scope)
        if reason is None:
            await self.app(scope, receive, send)
            return
        client = scope.get("client")
        source = str(client[0]) if client else ""
        if self._admit_record(source):
            await run_in_threadpool(self._record, scope, source, reason)
        elif self.audit_db is not None:
            self._count_unaudited(source)
        if scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 1008, "reason": "cross-origin WebSocket refused"})
        else:
            await error_response(403, "forbidden_origin", reason, "Origin")(scope, receive, send)
