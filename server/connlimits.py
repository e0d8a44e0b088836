"""Connection limits below the ASGI app: slow or unfinished request headers, and WebSocket streams.

uvicorn has no deadline for a request's headers: a client that opens a connection and
sends a header line every few seconds (slowloris) holds it forever, and enough of them hold
every file descriptor.  :func:`limited_http_protocol` builds a subclass of uvicorn's
httptools protocol that

* closes a connection whose request headers are not complete ``header_timeout_s`` after
  its first byte (or after the connection opened), and
* keeps at most ``max_incomplete`` connections sending headers: a new one over the cap closes
  the *oldest* of them, not itself.  A client finishes its headers within milliseconds, so a
  slowloris that keeps the cap full loses its own connections first; refusing the new one
  instead let one such client (12 connections/s, no credentials) shut every other client out:
  0 of 46 health checks were answered over 25 s, and
* answers 431 and closes the connection once a request's line and headers exceed
  ``max_header_bytes``, without waiting for the headers' end (``max_incomplete`` counts
  connections, not bytes, and llhttp sets no bound of its own: 100 MB of headers were buffered
  and answered); at most :data:`LINGER_BYTES` more are read and dropped before the close, and
* closes a connection whose request body stops arriving: no body byte for ``header_timeout_s``
  while the server is reading (2050 connections that sent one byte of a 100-byte body held every
  slot of ``max_connections``, and everyone else got 503, for as long as they stayed open).

:func:`short_close_websocket_protocol` builds uvicorn's WebSocket protocol with a short closing
handshake: after the server's close frame, a client that never answers it is cut off after
:data:`WS_CLOSE_TIMEOUT_S` rather than uvicorn's 10 s.  Every refused stream (a wrong token, a cap
reached) ends with the server's close frame, so 15 refused sockets from clients that did not
answer held 15 of ``max_connections`` for 10 s, and with ``max_connections=10`` everyone else got
503 for that long.

:class:`StreamSlots` caps the WebSocket streams open at once, in total and per user (the
stream route holds a slot for as long as its socket is open).
"""

from __future__ import annotations

import asyncio
import json
import threading
from collections import Counter
from collections.abc import AsyncIterator
from typing import Any

from fastapi import Depends, WebSocket
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol
from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol

from server.errors import TooManyRequests, error_body, websocket_refusal
from server.hardening import SECURITY_HEADERS
from server.principal import current_principal


def _headers_too_large(max_header_bytes: int) -> bytes:
    """The answer to a request whose headers are over the bound (the last thing its connection sends):
    the one JSON error body and the security headers, as every other error."""
    message = f"request line and headers exceed {max_header_bytes} bytes (max_header_bytes)"
    body = json.dumps(error_body(431, "request_header_fields_too_large", message, "headers")).encode()
    head = [b"HTTP/1.1 431 Request Header Fields Too Large", b"content-type: application/json", b"connection: close"]
    head += [name + b": " + value for name, value in SECURITY_HEADERS]
    head.append(b"content-length: %d" % len(body))
    return b"\r\n".join(head) + b"\r\n\r\n" + body


#: How long the server waits for a client's answer to its close frame before it closes the TCP
#: connection [s]: a client on loopback or a lab network answers within milliseconds.
WS_CLOSE_TIMEOUT_S = 2.0


def short_close_websocket_protocol(close_timeout_s: float = WS_CLOSE_TIMEOUT_S) -> type[WebSocketsSansIOProtocol]:
    """uvicorn's sans-I/O WebSocket protocol with a ``close_timeout_s`` closing handshake (see the module docstring)."""

    class ShortCloseWebSocketProtocol(WebSocketsSansIOProtocol):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self.close_timeout = close_timeout_s

    return ShortCloseWebSocketProtocol


#: Bytes read and dropped after a 431 before the connection is closed regardless [bytes].
LINGER_BYTES = 1 << 16


def limited_http_protocol(max_incomplete: int, header_timeout_s: float, max_header_bytes: int) -> type[HttpToolsProtocol]:
    """An :class:`HttpToolsProtocol` subclass enforcing the header and body limits (see the module docstring)."""
    incomplete: dict[Any, None] = {}  # connections sending headers, oldest first (insertion order)
    too_large = _headers_too_large(max_header_bytes)

    class LimitedHttpToolsProtocol(HttpToolsProtocol):
        _deadline: asyncio.TimerHandle | None = None
        _body_deadline: asyncio.TimerHandle | None = None
        _header_bytes = 0  # bytes received since the present request began, while its headers are unfinished
        _refused = False  # answered 431: the parser's further callbacks for this connection are ignored
        _drained_bytes = 0  # received (and dropped) since then

        def _refuse_headers(self) -> None:
            self._refused = True
            self._untrack()
            if self.transport.is_closing():
                return
            self.transport.write(too_large)
            if not self.transport.can_write_eof():  # TLS
                self.transport.close()
                return
            # a lingering close: the FIN follows the answer, and what the client still sends is read and
            # dropped for a while (closing with unread bytes would send a reset that can destroy the answer)
            self.transport.write_eof()
            self.loop.call_later(header_timeout_s, self.transport.close)

        def data_received(self, data: bytes) -> None:
            if self._refused:
                self._drained_bytes += len(data)
                if self._drained_bytes > LINGER_BYTES:
                    self.transport.close()  # a client that keeps sending is cut off
                return
            if self in incomplete:
                self._header_bytes += len(data)
            super().data_received(data)
            # still unfinished after this chunk: every byte counted belongs to the line and headers
            if self in incomplete and self._header_bytes > max_header_bytes:
                self._refuse_headers()

        def handle_websocket_upgrade(self) -> None:
            # refused headers that asked for an upgrade: the parser still reports it, but there is no
            # request to upgrade (uvicorn's handler then failed on the missing scope with a logged traceback)
            if self._refused:
                return
            super().handle_websocket_upgrade()

        def _arm_body(self) -> None:
            self._disarm_body()
            self._body_deadline = self.loop.call_later(header_timeout_s, self._body_overdue)

        def _disarm_body(self) -> None:
            if self._body_deadline is not None:
                self._body_deadline.cancel()
                self._body_deadline = None

        def _body_overdue(self) -> None:
            self._body_deadline = None
            cycle = self.cycle
            if cycle is None or not cycle.more_body or cycle.response_complete or self.transport.is_closing():
                return
            if self.flow.read_paused:  # the server stopped reading (the app has not taken the body yet): not the client's delay
                self._arm_body()
                return
            self.transport.close()

        def _track(self) -> None:
            incomplete.pop(self, None)
            incomplete[self] = None  # (again) the newest: its present request's headers began now
            if self._deadline is not None:
                self._deadline.cancel()
            self._deadline = self.loop.call_later(header_timeout_s, self._headers_overdue)

        def _untrack(self) -> None:
            incomplete.pop(self, None)
            if self._deadline is not None:
                self._deadline.cancel()
                self._deadline = None

        def _headers_overdue(self) -> None:
            if self in incomplete:
                self._untrack()
                self.transport.close()

        def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
            super().connection_made(transport)
            while len(incomplete) >= max_incomplete:
                oldest = next(iter(incomplete))
                oldest._untrack()
                oldest.transport.close()
            self._track()

        def on_message_begin(self) -> None:
            if self._refused:
                return
            super().on_message_begin()
            if self not in incomplete:
                self._track()

        def on_headers_complete(self) -> None:
            if self._refused:
                return
            # headers that arrived whole in one chunk are measured exactly here (4 bytes: ": " and CRLF)
            size = len(self.url) + sum(len(name) + len(value) + 4 for name, value in self.headers)
            if size > max_header_bytes:
                self._refuse_headers()  # no app task is started for it
                return
            self._untrack()
            self._header_bytes = 0
            super().on_headers_complete()
            if not self.parser.should_upgrade():
                self._arm_body()  # a request without a body completes at once and disarms it

        def on_body(self, body: bytes) -> None:
            if self._refused:
                return
            super().on_body(body)
            self._arm_body()

        def on_message_complete(self) -> None:
            if self._refused:
                return
            self._disarm_body()
            super().on_message_complete()

        def connection_lost(self, exc: Exception | None) -> None:
            self._untrack()
            self._disarm_body()
            super().connection_lost(exc)

    return LimitedHttpToolsProtocol


class StreamSlots:
    """Count open streams, in total and per user; refuse one over either cap."""

    def __init__(self, max_total: int, max_per_user: int) -> None:
        self.max_total, self.max_per_user = max_total, max_per_user
        self._per_user: Counter[str] = Counter()
        self._lock = threading.Lock()

    def acquire(self, user: str) -> str | None:
        """Take a slot for ``user``; the reason it is refused, or ``None``."""
        with self._lock:
            total = sum(self._per_user.values())
            if total >= self.max_total:
                return f"{self.max_total} streams are open (ws_max_connections); try again later"
            if self._per_user[user] >= self.max_per_user:
                return f"{user} has {self.max_per_user} streams open (ws_max_user_connections); close one"
            self._per_user[user] += 1
            return None

    def release(self, user: str) -> None:
        with self._lock:
            self._per_user[user] -= 1
            if self._per_user[user] <= 0:
                del self._per_user[user]

    def open_count(self) -> int:
        with self._lock:
            return sum(self._per_user.values())


async def _stream_slot(conn: WebSocket) -> AsyncIterator[None]:
    slots: StreamSlots = conn.app.state.stream_slots
    user = current_principal().username
    refused = slots.acquire(user)
    if refused:
        raise await websocket_refusal(conn, TooManyRequests.status, TooManyRequests.code, refused, None)
    try:
        yield
    finally:
        slots.release(user)


#: Dependency of the stream route (after its permission): holds a slot while the socket is open.
stream_slot = Depends(_stream_slot, scope="function")
