"""Live-session requests forwarded to the replica that runs the session, with a reply and a timeout.

A live session runs in the process that started it, but behind a reverse proxy its operator's
next request (lease renewal, a command, a limit edit, stop, reset, its state) may land on any
replica.  That replica sends the request as ``NOTIFY enginebench_control`` to the owner, which
runs it as its own request (same principal, same checks) and answers on
``NOTIFY enginebench_reply``: the response model as JSON or the error it raised, zlib-compressed
and base64-encoded in chunks below PostgreSQL's payload limit.  The requester waits at most
``replica_forward_timeout_s``; a replica that does not answer in time is a 504 that names it.
A forwarded error keeps its status, code, message and field, so a client cannot tell which
replica served it.
"""

from __future__ import annotations

import base64
import json
import logging
import threading
import uuid
import zlib
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from server.errors import ApiError, ReplicaTimeout, ServiceUnavailable
from server.principal import Principal, set_principal

log = logging.getLogger(__name__)

CONTROL_CHANNEL = "enginebench_control"
REPLY_CHANNEL = "enginebench_reply"
#: Characters of base64 per reply chunk (PostgreSQL refuses NOTIFY payloads from 8000 bytes on).
CHUNK_CHARS = 6000
#: Forwarded requests one replica serves at once (the listener thread only hands them over).
SERVE_THREADS = 2

#: ``handler(action, run_id, args)`` runs one forwarded request locally, under its principal.
Handler = Callable[[str, str, dict[str, Any]], dict[str, Any]]
Notify = Callable[[str, str], None]


class ForwardedError(ApiError):
    """An error the owning replica answered with, raised again here as it was there."""

    def __init__(self, status: int, code: str, message: str, field: str | None) -> None:
        super().__init__(message, field=field)
        self.status, self.code = status, code


@dataclass
class _Pending:
    done: threading.Event = field(default_factory=threading.Event)
    parts: dict[int, str] = field(default_factory=dict)
    n_parts: int = 0


def _encode(body: dict[str, Any]) -> list[str]:
    packed = base64.b64encode(zlib.compress(json.dumps(body, separators=(",", ":")).encode())).decode()
    return [packed[i : i + CHUNK_CHARS] for i in range(0, len(packed), CHUNK_CHARS)] or [""]


def _decode(parts: list[str]) -> dict[str, Any]:
    body: dict[str, Any] = json.loads(zlib.decompress(base64.b64decode("".join(parts))))
    return body


class Forwarder:
    """Sends live-session requests to their owner and serves the ones other replicas send here."""

    def __init__(self, replica_id: str, notify: Notify, timeout_s: float) -> None:
        self.replica_id = replica_id
        self.timeout_s = timeout_s
        self.handler: Handler | None = None
        self._notify = notify
        self._pending: dict[str, _Pending] = {}
        self._lock = threading.Lock()
        self._pool = ThreadPoolExecutor(SERVE_THREADS, thread_name_prefix="forwarded")

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    # --- the requesting replica --------------------------------------------------------------
    def request(self, owner: str, owner_name: str, run_id: str, action: str, args: dict[str, Any], who: Principal) -> Any:
        """Run ``action`` on live session ``run_id`` at replica ``owner``; returns its JSON result or raises its error.

        ``owner_name`` names the replica in the timeout's message (host, pid, id).
        """
        req = uuid.uuid4().hex
        pending = _Pending()
        with self._lock:
            self._pending[req] = pending
        msg = {
            "op": "live",
            "replica": owner,
            "from": self.replica_id,
            "req": req,
            "run_id": run_id,
            "action": action,
            "args": args,
            "principal": {"username": who.username, "role": who.role, "via": who.via, "token_id": who.token_id},
        }
        try:
            self._notify(CONTROL_CHANNEL, json.dumps(msg, separators=(",", ":")))
            if not pending.done.wait(self.timeout_s):
                raise ReplicaTimeout(
                    f"the server replica running live session {run_id} ({owner_name}) did not answer within "
                    f"{self.timeout_s:g} s; it may be overloaded or have stopped",
                    field="id",
                )
        finally:
            with self._lock:
                self._pending.pop(req, None)
        body = _decode([pending.parts[i] for i in range(pending.n_parts)])
        if "error" in body:
            e = body["error"]
            raise ForwardedError(int(e["status"]), str(e["code"]), str(e["message"]), e["field"])
        return body["ok"]

    def on_reply(self, msg: dict[str, Any]) -> None:
        """A reply chunk from another replica (the listener thread calls this)."""
        if msg.get("to") != self.replica_id:
            return
        with self._lock:
            pending = self._pending.get(str(msg["req"]))
        if pending is None:  # it timed out already
            return
        pending.parts[int(msg["i"])] = str(msg["part"])
        pending.n_parts = int(msg["n"])
        if len(pending.parts) == pending.n_parts:
            pending.done.set()

    # --- the owning replica ------------------------------------------------------------------
    def serve(self, msg: dict[str, Any]) -> None:
        """Run a request forwarded here on a worker thread and send its reply (the listener calls this)."""
        self._pool.submit(self._serve, msg)

    def _serve(self, msg: dict[str, Any]) -> None:
        try:
            if self.handler is None:
                raise ServiceUnavailable("the replica running this session is shutting down")
            set_principal(Principal(**msg["principal"]))
            body: dict[str, Any] = {"ok": self.handler(str(msg["action"]), str(msg["run_id"]), dict(msg["args"]))}
        except ApiError as exc:
            body = {"error": {"status": exc.status, "code": exc.code, "message": exc.message, "field": exc.field}}
        except Exception:  # the requester gets an answer, never a timeout, for a failure here
            log.exception("forwarded %s of live session %s failed", msg.get("action"), msg.get("run_id"))
            body = {"error": {"status": 500, "code": "internal_error", "message": "internal server error", "field": None}}
        parts = _encode(body)
        try:
            for i, part in enumerate(parts):
                reply = {"to": msg["from"], "req": msg["req"], "i": i, "n": len(parts), "part": part}
                self._notify(REPLY_CHANNEL, json.dumps(reply, separators=(",", ":")))
        except Exception:
            log.exception("replying to a forwarded %s of live session %s failed", msg.get("action"), msg.get("run_id"))
