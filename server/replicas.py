"""Several ``enginebench serve`` replicas on one PostgreSQL history and one data directory.

Each replica has a row in ``replicas`` that it heartbeats every ``replica_heartbeat_s``.
Batch runs are posted as ``queued`` with no replica; the poster sends ``NOTIFY
enginebench_jobs`` and every replica, woken by its ``LISTEN``, claims queued runs with
``SELECT ... FOR UPDATE SKIP LOCKED`` (so exactly one replica takes each) while its job runner
has room.  A cancel for a run another replica executes travels as ``NOTIFY enginebench_control``
to the replica that owns it.  A replica whose heartbeat is older than ``replica_dead_after_s``
is dead: any replica's heartbeat turns its active runs ``interrupted`` and removes it.

What a replica publishes to its stream hub (samples, events, status, end of the runs and
live sessions it runs) is relayed on ``enginebench_stream`` to the other replicas' hubs, so a
client can watch a run on any replica.  Every request on a live session that reaches another
replica (lease, commands, stop, e-stop, reset, limits, its state...) is forwarded to the one that
runs it and answered from there (:mod:`server.forwarding`).  Job messages are only wake-ups:
after (re)connecting its listener a replica claims whatever is queued, so one that missed
notifications while disconnected catches up from the database.
SQLite keeps its single server per data directory and uses none of this.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import threading
import uuid
from collections.abc import Callable
from datetime import timedelta
from typing import Any

import numpy as np
import psycopg
from sqlalchemy import text

from server.db import ACTIVE_STATUSES, Database, ReplicaRow, RunRow, utcnow
from server.errors import ServiceUnavailable
from server.forwarding import CONTROL_CHANNEL, REPLY_CHANNEL, Forwarder
from server.hub import StreamHub
from server.jobs import JobRunner
from server.live import LiveManager
from server.principal import current_principal
from server.settings import Settings

log = logging.getLogger(__name__)

JOBS_CHANNEL = "enginebench_jobs"
STREAM_CHANNEL = "enginebench_stream"
#: PostgreSQL refuses NOTIFY payloads from 8000 bytes on; sample blocks are split below this.
MAX_PAYLOAD_BYTES = 7000
#: The listener checks for shutdown this often while it waits for notifications [s].
LISTEN_WAIT_S = 0.25

_CLAIM = text(
    "SELECT id, config FROM runs WHERE status = 'queued' AND replica_id IS NULL AND kind <> 'live' "
    "ORDER BY created_at, id LIMIT 1 FOR UPDATE SKIP LOCKED"
)


class RelayedHub(StreamHub):
    """A stream hub that also relays what this replica publishes to the other replicas' hubs.

    The coordinator sets :attr:`relay`; messages received from other replicas go through
    :meth:`receive`, which publishes locally without relaying back.
    """

    relay: Callable[[str, str, Any], None] | None = None

    def _send(self, op: str, run_id: str, body: Any) -> None:
        if self.relay is not None:
            self.relay(op, run_id, body)

    def open(self, run_id: str) -> None:
        super().open(run_id)
        self._send("open", run_id, None)

    def publish_samples(self, run_id: str, block: dict[str, np.ndarray]) -> None:
        super().publish_samples(run_id, block)
        if self.relay is not None:
            names = list(block)
            n = len(block[names[0]]) if names else 0
            rows_per = max(1, int(n * MAX_PAYLOAD_BYTES / max(1, 24 * len(names) * n + 200)))
            for lo in range(0, n, rows_per):
                self._send(
                    "samples",
                    run_id,
                    {k: np.asarray(v[lo : lo + rows_per], dtype=float).round(6).tolist() for k, v in block.items()},
                )

    def publish_status(self, run_id: str, status: str, progress: float) -> None:
        super().publish_status(run_id, status, progress)
        self._send("status", run_id, [status, progress])

    def publish_event(self, run_id: str, event: dict[str, Any]) -> None:
        super().publish_event(run_id, event)
        self._send("event", run_id, event)

    def publish_end(self, run_id: str, status: str) -> None:
        super().publish_end(run_id, status)
        self._send("end", run_id, status)

    def receive(self, op: str, run_id: str, body: Any) -> None:
        """Publish a message relayed by another replica, here only."""
        if op == "open":
            super().open(run_id)
        elif op == "samples":
            super().publish_samples(run_id, {k: np.asarray(v, dtype=np.float64) for k, v in body.items()})
        elif op == "status":
            super().publish_status(run_id, str(body[0]), float(body[1]))
        elif op == "event":
            super().publish_event(run_id, body)
        elif op == "end":
            super().publish_end(run_id, str(body))


class ReplicaCoordinator:
    """This replica's heartbeat, listener and job claims (PostgreSQL only)."""

    def __init__(self, settings: Settings, db: Database, hub: StreamHub, jobs: JobRunner, live: LiveManager) -> None:
        self.settings = settings
        self.live = live
        self.db = db
        self.hub = hub
        self.jobs = jobs
        self.id = uuid.uuid4().hex
        self._stop = threading.Event()
        self._claim_lock = threading.Lock()
        self._threads: list[threading.Thread] = []
        self._notify_lock = threading.Lock()
        self._notify_conn: psycopg.Connection[Any] | None = None
        self.forwarder = Forwarder(self.id, self._notify, settings.replica_forward_timeout_s)

    # --- lifecycle --------------------------------------------------------------------------
    def start(self) -> None:
        """Register, reap dead replicas, then heartbeat and listen in two threads."""
        self.db.write(lambda s: s.add(ReplicaRow(id=self.id, host=socket.gethostname()[:255], pid=os.getpid())))
        self.reap()
        self.jobs.on_slot_free = self.claim
        if isinstance(self.hub, RelayedHub):
            self.hub.relay = self._relay
        for target, name in ((self._heartbeat, "replica-heartbeat"), (self._listen, "replica-listener")):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)

    def stop(self) -> None:
        """Stop the threads and deregister (the job runner marks what it still ran as it stops)."""
        self._stop.set()  # the listener wakes within LISTEN_WAIT_S
        for t in self._threads:
            t.join(timeout=5)
        self.forwarder.close()
        if isinstance(self.hub, RelayedHub):
            self.hub.relay = None
        with self._notify_lock:
            if self._notify_conn is not None:
                self._notify_conn.close()
                self._notify_conn = None
        self.db.write(lambda s: s.execute(text("DELETE FROM replicas WHERE id = :i"), {"i": self.id}))

    # --- jobs -------------------------------------------------------------------------------
    def announce(self) -> None:
        """Tell every replica (this one too) that a run is waiting to be claimed."""
        self._notify(JOBS_CHANNEL, "")

    def check_queue(self) -> None:
        """Raise :class:`ServiceUnavailable` when ``max_queued_jobs`` runs already wait unclaimed (all replicas)."""
        with self.db.read() as session:
            n = session.execute(text("SELECT count(*) FROM runs WHERE status = 'queued' AND replica_id IS NULL")).scalar_one()
        if n >= self.settings.max_queued_jobs:
            raise ServiceUnavailable(f"{n} runs are already waiting for a replica; try again later")

    def claim(self) -> int:
        """Claim and start queued runs while this replica's workers are free; returns how many."""
        n = 0
        with self._claim_lock:
            while not self._stop.is_set() and self.jobs.can_start_now():

                def _take(session: Any) -> tuple[str, dict[str, Any]] | None:
                    row = session.execute(_CLAIM).first()
                    if row is None:
                        return None
                    session.execute(text("UPDATE runs SET replica_id = :r WHERE id = :i"), {"r": self.id, "i": row[0]})
                    return str(row[0]), row[1] if isinstance(row[1], dict) else json.loads(row[1])

                taken = self.db.write(_take)
                if taken is None:
                    break
                run_id, config = taken
                self.hub.open(run_id)
                try:
                    self.jobs.submit(run_id, config)
                except Exception as exc:
                    log.exception("starting claimed run %s failed", run_id)
                    params = {"w": f"the replica that claimed it could not start it: {exc}"[:2000], "t": utcnow(), "i": run_id}
                    self.db.write(
                        lambda s, p=params: s.execute(  # type: ignore[misc]
                            text("UPDATE runs SET status = 'failed', reason = :w, finished_at = :t WHERE id = :i"), p
                        )
                    )
                    self.hub.publish_end(run_id, "failed")
                n += 1
        return n

    def owner(self, run_id: str) -> str | None:
        """The replica running ``run_id`` (``None``: not claimed)."""
        with self.db.read() as session:
            row = session.get(RunRow, run_id)
        return None if row is None else row.replica_id

    def cancel_elsewhere(self, run_id: str) -> bool:
        """Cancel a run this replica does not run: a still unclaimed one at once, else via its owner."""

        def _unclaimed(session: Any) -> bool:
            res = session.execute(
                text(
                    "UPDATE runs SET status = 'cancelled', reason = 'cancelled by request before it started', "
                    "finished_at = :t WHERE id = :i AND status = 'queued' AND replica_id IS NULL"
                ),
                {"t": utcnow(), "i": run_id},
            )
            return bool(res.rowcount)

        if self.db.write(_unclaimed):
            self.hub.publish_end(run_id, "cancelled")
            return True
        return self._forward(run_id, "cancel")

    def forward_live(self, owner: str, run_id: str, action: str, args: dict[str, Any]) -> Any:
        """Run a request on live session ``run_id`` at the replica ``owner`` that runs it; returns its JSON answer."""
        with self.db.read() as session:
            row = session.get(ReplicaRow, owner)
        name = f"replica {owner[:8]}" + ("" if row is None else f" on {row.host}, pid {row.pid}")
        return self.forwarder.request(owner, name, run_id, action, args, current_principal())

    def _forward(self, run_id: str, op: str) -> bool:
        owner = self.owner(run_id)
        if owner is None or owner == self.id:
            return False
        self._notify(CONTROL_CHANNEL, json.dumps({"op": op, "run_id": run_id, "replica": owner}))
        return True

    def _notify(self, channel: str, payload: str) -> None:
        """NOTIFY on this replica's own autocommit connection (in order, from any thread)."""
        with self._notify_lock:
            for attempt in (1, 2):
                try:
                    if self._notify_conn is None or self._notify_conn.closed:
                        self._notify_conn = psycopg.connect(self._dsn(), autocommit=True)
                    self._notify_conn.execute("SELECT pg_notify(%s, %s)", (channel, payload))
                    return
                except psycopg.OperationalError:
                    self._notify_conn = None
                    if attempt == 2:
                        raise

    def _relay(self, op: str, run_id: str, body: Any) -> None:
        try:
            self._notify(
                STREAM_CHANNEL,
                json.dumps({"src": self.id, "op": op, "run": run_id, "body": body}, separators=(",", ":"), default=float),
            )
        except Exception:  # a stream message lost; the run's state is still in the database
            log.warning("relaying %s of run %s to the other replicas failed", op, run_id, exc_info=True)

    # --- liveness ---------------------------------------------------------------------------
    def reap(self) -> int:
        """Dead replicas' active runs become ``interrupted``; their rows are removed. Returns the runs marked."""
        cutoff = utcnow() - timedelta(seconds=self.settings.replica_dead_after_s)

        def _do(session: Any) -> int:
            dead = [
                r[0]
                for r in session.execute(
                    text("SELECT id FROM replicas WHERE heartbeat_at < :c FOR UPDATE SKIP LOCKED"), {"c": cutoff}
                )
            ]
            live = {r[0] for r in session.execute(text("SELECT id FROM replicas"))} - set(dead)
            rows = session.execute(
                text(
                    "SELECT id, replica_id, started_at FROM runs WHERE status = ANY(:a) AND replica_id IS NOT NULL "
                    "FOR UPDATE SKIP LOCKED"
                ),
                {"a": list(ACTIVE_STATUSES)},
            ).all()
            orphaned = [r for r in rows if r[1] not in live]
            for run_id, replica, started in orphaned:
                session.execute(
                    text("UPDATE runs SET status = 'interrupted', reason = :w, finished_at = :t WHERE id = :i"),
                    {
                        "w": f"the server replica running it ({replica[:8]}) stopped while it was "
                        + ("queued" if started is None else "running"),
                        "t": utcnow(),
                        "i": run_id,
                    },
                )
            if dead:
                session.execute(text("DELETE FROM replicas WHERE id = ANY(:d)"), {"d": dead})
            return len(orphaned)

        n: int = self.db.write(_do)
        if n:
            log.warning("marked %d run(s) of stopped replicas as interrupted", n)
        return n

    def _heartbeat(self) -> None:
        while not self._stop.wait(self.settings.replica_heartbeat_s):
            try:
                self.db.write(
                    lambda s: s.execute(
                        text("UPDATE replicas SET heartbeat_at = :t WHERE id = :i"), {"t": utcnow(), "i": self.id}
                    )
                )
                self.reap()
            except Exception:
                log.exception("replica heartbeat failed")

    # --- the listener -----------------------------------------------------------------------
    def _dsn(self) -> str:
        return self.db.engine.url.set(drivername="postgresql").render_as_string(hide_password=False)

    def _listen(self) -> None:
        while not self._stop.is_set():
            try:
                with psycopg.connect(self._dsn(), autocommit=True) as conn:
                    conn.execute(f"LISTEN {JOBS_CHANNEL}")
                    conn.execute(f"LISTEN {CONTROL_CHANNEL}")
                    conn.execute(f"LISTEN {REPLY_CHANNEL}")
                    conn.execute(f"LISTEN {STREAM_CHANNEL}")
                    self.claim()  # catch up on whatever was posted while not listening
                    while not self._stop.is_set():
                        for note in conn.notifies(timeout=LISTEN_WAIT_S, stop_after=1):
                            self._on_notify(note.channel, note.payload)
            except psycopg.Error:
                if not self._stop.is_set():
                    log.warning("replica listener lost its connection; reconnecting", exc_info=True)
                    self._stop.wait(1.0)

    def _on_notify(self, channel: str, payload: str) -> None:
        try:
            if channel == JOBS_CHANNEL:
                self.claim()
            elif channel == STREAM_CHANNEL:
                msg = json.loads(payload)
                if msg["src"] != self.id and isinstance(self.hub, RelayedHub):
                    self.hub.receive(msg["op"], msg["run"], msg["body"])
            elif channel == REPLY_CHANNEL:
                self.forwarder.on_reply(json.loads(payload))
            elif channel == CONTROL_CHANNEL:
                msg = json.loads(payload)
                if msg.get("replica") != self.id:
                    return
                run_id = str(msg["run_id"])
                if msg["op"] == "live":
                    self.forwarder.serve(msg)
                elif self.live.get(run_id) is not None:
                    self.live.stop(run_id, None, "cancel")
                else:
                    self.jobs.cancel(run_id)
        except Exception:
            log.exception("handling %s notification %r failed", channel, payload[:200])
