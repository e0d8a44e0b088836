"""Interactive bench sessions (kind ``live``), run in-process and paced to wall-clock time.

Each session has its own thread that advances the simulator every ``live_tick_s`` by as
many 1 ms steps as wall time × ``realtime_factor`` calls for (catching up after a late
tick, never more than one second of simulated time at once).  The simulator and its
overspeed trip run in that loop, never in a client.  One client controls a session at a
time through a lease token that expires after ``live_lease_s`` unless renewed; others
watch the stream.  The emergency stop needs no lease.  A watchdog stops a session once no
client has held the lease for ``live_unattended_stop_s`` (a closed tab, a dead script),
so a bench is never left running with nobody in control.  At the end the full-resolution
rows are stored like any run.
"""

from __future__ import annotations

import logging
import secrets
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from engine_core.config import LiveConfig
from engine_core.live import LiveSession, StopKind
from engine_core.runs import rows_to_channels
from server.db import Database, RunRow, utcnow
from server.decimate import rate_decimate
from server.errors import Conflict
from server.hub import StreamHub, jsonable
from server.settings import Settings
from server.storage import write_signals

log = logging.getLogger(__name__)

#: Most simulated time advanced in one tick after a stall [s].
MAX_CATCH_UP_S = 1.0


@dataclass
class LiveRun:
    run_id: str
    session: LiveSession
    lock: threading.Lock = field(default_factory=threading.Lock)
    stop_requested: threading.Event = field(default_factory=threading.Event)
    stop_how: StopKind | None = None  # a requested stop, applied by the loop at the current time
    lease_token: str | None = None
    lease_expires: float = 0.0
    thread: threading.Thread | None = None
    started_monotonic: float = 0.0
    attended_monotonic: float = 0.0  # last time a client held the lease (or the start)
    checkpoint: threading.Thread | None = None


class LiveManager:
    """Starts, paces, commands and ends live sessions."""

    def __init__(self, settings: Settings, db: Database, hub: StreamHub) -> None:
        self.settings = settings
        self.db = db
        self.hub = hub
        self._runs: dict[str, LiveRun] = {}
        self._lock = threading.Lock()

    def check_capacity(self) -> None:
        with self._lock:
            if len(self._runs) >= self.settings.max_live_sessions:
                raise Conflict(f"{self.settings.max_live_sessions} live sessions are already running; stop one first")

    def start(self, run_id: str, config: LiveConfig) -> None:
        """Start a session for a stored run (its row must already exist)."""
        with self._lock:
            if len(self._runs) >= self.settings.max_live_sessions:
                raise Conflict(f"{self.settings.max_live_sessions} live sessions are already running; stop one first")
            run = LiveRun(run_id, LiveSession.start(config))
            self._runs[run_id] = run
        started_at = utcnow()

        def _mark(session: Any) -> None:
            row = session.get(RunRow, run_id)
            if row is not None:
                row.status, row.started_at = "running", started_at
                session.add(row)

        self.db.write(_mark)
        self.hub.publish_status(run_id, "running", 0.0)
        run.thread = threading.Thread(target=self._loop, args=(run,), name=f"live-{run_id[:8]}", daemon=True)
        run.thread.start()

    def count(self) -> int:
        with self._lock:
            return len(self._runs)

    def get(self, run_id: str) -> LiveRun | None:
        with self._lock:
            return self._runs.get(run_id)

    def _require(self, run_id: str) -> LiveRun:
        run = self.get(run_id)
        if run is None:
            raise Conflict("this run is not a running live session", field="id")
        return run

    # --- lease --------------------------------------------------------------------------
    def lease(self, run_id: str, token: str | None) -> tuple[str, float]:
        """Take (or renew with the current ``token``) the control lease; returns token and expiry (monotonic)."""
        run = self._require(run_id)
        now = time.monotonic()
        with run.lock:
            held = run.lease_token is not None and run.lease_expires > now
            if held and token != run.lease_token:
                raise Conflict("another client holds the control lease of this session", field="X-Lease-Token")
            if not held or run.lease_token is None:
                run.lease_token = secrets.token_urlsafe(18)
            run.lease_expires = now + self.settings.live_lease_s
            return run.lease_token, run.lease_expires

    def release(self, run_id: str, token: str | None) -> None:
        run = self._require(run_id)
        with run.lock:
            self._check_lease(run, token)
            run.lease_token, run.lease_expires = None, 0.0

    def _check_lease(self, run: LiveRun, token: str | None) -> None:
        if run.lease_token is None or run.lease_expires <= time.monotonic():
            raise Conflict("no control lease is held; POST /api/runs/{id}/lease first", field="X-Lease-Token")
        if token != run.lease_token:
            raise Conflict("another client holds the control lease of this session", field="X-Lease-Token")

    # --- operator actions ---------------------------------------------------------------
    def command(self, run_id: str, token: str | None, **demands: Any) -> dict[str, Any]:
        """Apply operator demands; returns the new demand."""
        run = self._require(run_id)
        with run.lock:
            self._check_lease(run, token)
            demand = run.session.command(**{k: v for k, v in demands.items() if v is not None})
        return dict(vars(demand))

    def stop(self, run_id: str, token: str | None, how: StopKind) -> None:
        """Request a stop; a normal (``"operator"``) stop needs the lease if one is held."""
        run = self._require(run_id)
        with run.lock:
            if how == "operator":
                held = run.lease_token is not None and run.lease_expires > time.monotonic()
                if held:
                    self._check_lease(run, token)
            if run.session.status != "running":
                raise Conflict(f"the session is already {run.session.status}", field="status")
            run.stop_how = _stronger(run.stop_how, how)
        run.stop_requested.set()

    def demand(self, run_id: str) -> dict[str, Any] | None:
        run = self.get(run_id)
        if run is None:
            return None
        return dict(vars(run.session.demand))

    def lease_held(self, run_id: str) -> bool:
        run = self.get(run_id)
        return run is not None and run.lease_token is not None and run.lease_expires > time.monotonic()

    def stop_all(self) -> None:
        with self._lock:
            runs = list(self._runs.values())
        for run in runs:
            with run.lock:
                run.stop_how = _stronger(run.stop_how, "shutdown")
            run.stop_requested.set()
        for run in runs:
            if run.thread is not None:
                run.thread.join(timeout=10)

    # --- the paced loop -----------------------------------------------------------------
    def _loop(self, run: LiveRun) -> None:
        session = run.session
        factor = session.config.realtime_factor
        tick = self.settings.live_tick_s
        t0 = time.monotonic()
        run.started_monotonic = run.attended_monotonic = t0
        unattended_s = self.settings.live_unattended_stop_s
        steps_done = 0
        n_events = 0
        max_steps = int(MAX_CATCH_UP_S * 1000)
        last_checkpoint = t0
        try:
            while True:
                target = int((time.monotonic() - t0) * factor * 1000.0)
                n = min(max(0, target - steps_done), max_steps)
                with run.lock:
                    rows = session.advance(n) if n > 0 else None
                    now = time.monotonic()
                    if run.lease_token is not None and run.lease_expires > now:
                        run.attended_monotonic = now
                    if run.stop_how is not None:
                        session.stop(run.stop_how)
                    elif unattended_s > 0 and now - run.attended_monotonic > unattended_s:
                        session.stop("unattended", unattended_s=unattended_s)
                    new_events = session.events[n_events:]
                    n_events = len(session.events)
                    status = session.status
                    duration = session.config.max_duration_s
                # after a stall longer than MAX_CATCH_UP_S the session skips ahead rather than racing
                steps_done = steps_done + n if target - steps_done <= max_steps else target
                if rows is not None and len(rows):
                    block = rate_decimate(rows_to_channels(rows), self.settings.stream_sample_rate_hz)
                    self.hub.publish_samples(run.run_id, block)
                    self.hub.publish_status(run.run_id, status, min(1.0, session.time_s / duration))
                for event in new_events:
                    self.hub.publish_event(run.run_id, jsonable(dict(event)))
                if status != "running":
                    break
                if time.monotonic() - last_checkpoint >= self.settings.live_checkpoint_s:
                    last_checkpoint = time.monotonic()
                    self._start_checkpoint(run)
                next_tick = t0 + (int((time.monotonic() - t0) / tick) + 1) * tick
                run.stop_requested.wait(max(0.0, next_tick - time.monotonic()))
        except Exception as exc:  # a failed session still ends and is stored
            log.exception("live session %s failed", run.run_id)
            with run.lock:
                session.status, session.reason = "failed", f"{type(exc).__name__}: {exc}"
        self._finish(run, time.monotonic() - t0)

    def _start_checkpoint(self, run: LiveRun) -> None:
        """Save the session's signals so far in the background (skipped while one is running)."""
        if run.checkpoint is not None and run.checkpoint.is_alive():
            return
        with run.lock:
            rows = run.session.rows()
            events = [jsonable(dict(e)) for e in run.session.events]
        run.checkpoint = threading.Thread(target=self._checkpoint, args=(run.run_id, rows, events), daemon=True,
                                          name=f"checkpoint-{run.run_id[:8]}")
        run.checkpoint.start()

    def _checkpoint(self, run_id: str, rows: Any, events: list[dict[str, Any]]) -> None:
        if not len(rows):
            return
        try:
            # its own file name, so no reader's cache of the final file can go stale
            signals_file = write_signals(self.settings.signals_dir, f"{run_id}-checkpoint", rows_to_channels(rows))
        except OSError:
            log.exception("checkpoint of live session %s failed", run_id)
            return

        def _store(db_session: Any) -> None:
            row = db_session.get(RunRow, run_id)
            if row is not None and row.status == "running":
                row.signals_file, row.n_samples, row.events = signals_file, len(rows), events
                row.sim_duration_s = float(len(rows)) / 1000.0
                db_session.add(row)

        self.db.write(_store)

    def _finish(self, run: LiveRun, wall_s: float) -> None:
        if run.checkpoint is not None:
            run.checkpoint.join()  # the final write must not race an older checkpoint
        session = run.session
        with run.lock:
            rows = session.rows()
            status, reason = session.status, session.reason
            events = [jsonable(dict(e)) for e in session.events]
        signals_file = None
        if len(rows):
            try:
                signals_file = write_signals(self.settings.signals_dir, run.run_id, rows_to_channels(rows))
            except OSError as exc:
                status, reason = "failed", f"could not store signals: {exc}"
        n = len(rows)

        def _store(db_session: Any) -> None:
            row = db_session.get(RunRow, run.run_id)
            if row is None:
                return
            row.status, row.reason, row.finished_at, row.wall_duration_s = status, reason, utcnow(), wall_s
            row.events, row.signals_file, row.n_samples = events, signals_file, n
            row.sim_duration_s = float(n) / 1000.0
            row.progress = 1.0  # ended: whatever the reason, nothing is left to run
            row.summary = _live_summary(rows)
            db_session.add(row)

        self.db.write(_store)
        if signals_file is not None:
            (self.settings.signals_dir / f"{run.run_id}-checkpoint.npz").unlink(missing_ok=True)
        with self._lock:
            self._runs.pop(run.run_id, None)
        self.hub.publish_end(run.run_id, status)


#: Which requested stop wins when several arrive before the loop applies one.
_STOP_RANK = {"shutdown": 0, "operator": 1, "cancel": 2, "emergency": 3}


def _stronger(current: StopKind | None, new: StopKind) -> StopKind:
    return new if current is None or _STOP_RANK[new] > _STOP_RANK[current] else current


def _live_summary(rows: Any) -> dict[str, Any]:
    if not len(rows):
        return {"n_samples": 0}
    ch = rows_to_channels(rows)
    return {
        "n_samples": len(rows),
        "duration_s": float(len(rows)) / 1000.0,
        "final_speed_rpm": float(ch["speed_rpm"][-1]),
        "max_speed_rpm": float(ch["speed_rpm"].max()),
        "min_speed_rpm": float(ch["speed_rpm"].min()),
        "max_engine_torque_nm": float(ch["engine_torque_nm"].max()),
    }

