"""Job runner: batch runs in a pool of worker processes, off the event loop.

Each job gets a cancel slot in a shared byte array (cooperative cancellation: the worker
polls it between chunks).  Workers report through one multiprocessing queue; a
dispatcher thread here turns those messages into database writes (through the one
writer path) and hub publications.  Because the ``result`` message travels on the same
queue as the samples, the stream's ``end`` always follows its last frame.
"""

from __future__ import annotations

import functools
import logging
import multiprocessing as mp
import threading
import time
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from datetime import UTC, datetime
from typing import Any

from server.db import Database, ModelRow, RunRow, utcnow
from server.errors import ServiceUnavailable
from server.hub import StreamHub
from server.settings import Settings
from server.worker import JobResult, JobSpec, init_worker, ping, run_job

log = logging.getLogger(__name__)


class JobRunner:
    """Submits, cancels and completes batch jobs."""

    def __init__(self, settings: Settings, db: Database, hub: StreamHub) -> None:
        self.settings = settings
        self.db = db
        self.hub = hub
        self._ctx = mp.get_context("spawn")
        self._n_slots = settings.max_queued_jobs
        self._cancel: Any = self._ctx.Array("b", self._n_slots, lock=False)
        self._queue: Any = self._ctx.Queue()
        self._lock = threading.Lock()
        self._free_slots = list(range(self._n_slots))
        self._jobs: dict[str, tuple[int, Future[str]]] = {}
        self._progress: dict[str, tuple[float, str]] = {}
        self._started: dict[str, float] = {}
        self._pool: ProcessPoolExecutor | None = None
        self._dispatcher: threading.Thread | None = None
        self.ready = threading.Event()

    # --- lifecycle ----------------------------------------------------------------------
    def start(self) -> None:
        self._pool = self._new_pool()
        self._dispatcher = threading.Thread(target=self._dispatch, name="job-dispatcher", daemon=True)
        self._dispatcher.start()
        threading.Thread(target=self._warm, name="job-warm-up", daemon=True).start()

    def _new_pool(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            max_workers=self.settings.max_workers,
            mp_context=self._ctx,
            initializer=init_worker,
            initargs=(self._queue, self._cancel, self.settings.warm_up),
        )

    def _warm(self) -> None:
        """Start every worker now (each warms the simulator up in its initializer)."""
        try:
            assert self._pool is not None
            futures = [self._pool.submit(ping) for _ in range(self.settings.max_workers)]
            for f in futures:
                f.result(timeout=300)
        except Exception:
            log.exception("worker warm-up failed")
        self.ready.set()

    def shutdown(self) -> None:
        with self._lock:
            for slot, _ in self._jobs.values():
                self._cancel[slot] = 1
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
        self._queue.put(None)
        if self._dispatcher is not None:
            self._dispatcher.join(timeout=10)

    # --- API ----------------------------------------------------------------------------
    def check_capacity(self) -> None:
        """Raise :class:`ServiceUnavailable` if no more jobs can be queued."""
        with self._lock:
            if not self._free_slots:
                raise ServiceUnavailable(f"{self._n_slots} jobs are already queued or running; try again later")

    def submit(self, run_id: str, config: dict[str, Any]) -> None:
        """Queue a stored run for execution."""
        with self._lock:
            if not self._free_slots:
                raise ServiceUnavailable(f"{self._n_slots} jobs are already queued or running; try again later")
            slot = self._free_slots.pop()
            self._cancel[slot] = 0
            spec = JobSpec(
                run_id=run_id,
                slot=slot,
                config=config,
                signals_dir=str(self.settings.signals_dir.resolve()),
                max_duration_s=self.settings.max_run_duration_s,
                time_limit_s=self.settings.job_time_limit_s,
                max_realtime_factor=self.settings.job_max_realtime_factor,
                stream_rate_hz=self.settings.stream_sample_rate_hz,
            )
            assert self._pool is not None
            try:
                future = self._pool.submit(run_job, spec)
            except BrokenProcessPool:
                self._pool = self._new_pool()
                future = self._pool.submit(run_job, spec)
            self._jobs[run_id] = (slot, future)
        future.add_done_callback(functools.partial(self._on_future_done, run_id))

    def cancel(self, run_id: str) -> bool:
        """Ask a job to stop; ``False`` if it is not (or no longer) active here."""
        with self._lock:
            entry = self._jobs.get(run_id)
            if entry is None:
                return False
            slot, future = entry
            self._cancel[slot] = 1
        if future.cancel():  # still queued: it will never start
            self._finish(run_id, JobResult(run_id, "cancelled", "cancelled by request before it started"))
        return True

    def progress(self, run_id: str) -> tuple[float, str] | None:
        return self._progress.get(run_id)

    def active_count(self) -> int:
        with self._lock:
            return len(self._jobs)

    # --- completion ---------------------------------------------------------------------
    def _on_future_done(self, run_id: str, future: Future[str]) -> None:
        if future.cancelled():
            return
        exc = future.exception()
        if exc is not None:  # the worker died (or could not report); its result message never came
            reason = "the worker process died" if isinstance(exc, BrokenProcessPool) else f"{type(exc).__name__}: {exc}"
            self._finish(run_id, JobResult(run_id, "failed", reason))

    def _dispatch(self) -> None:
        while True:
            msg = self._queue.get()
            if msg is None:
                return
            try:
                self._handle(msg)
            except Exception:
                log.exception("failed to handle worker message %r", msg[:2])

    def _handle(self, msg: tuple[Any, ...]) -> None:
        kind, run_id = msg[0], msg[1]
        if kind == "samples":
            self.hub.publish_samples(run_id, msg[2])
        elif kind == "event":
            self.hub.publish_event(run_id, msg[2])
        elif kind == "progress":
            self._progress[run_id] = (msg[2], msg[3])
            self.hub.publish_status(run_id, "running", msg[2])
        elif kind == "started":
            self._started[run_id] = time.monotonic()
            started_at = datetime.fromtimestamp(msg[2], UTC)

            def _mark(session: Any) -> None:
                row = session.get(RunRow, run_id)
                if row is not None and row.status == "queued":
                    row.status, row.started_at = "running", started_at
                    session.add(row)

            self.db.write(_mark)
            self.hub.publish_status(run_id, "running", 0.0)
        elif kind == "result":
            self._finish(run_id, msg[2])

    def _finish(self, run_id: str, result: JobResult) -> None:
        with self._lock:
            entry = self._jobs.pop(run_id, None)
            if entry is None:
                return  # already finished (e.g. a result after the future failed)
            self._free_slots.append(entry[0])
        last_progress = self._progress.pop(run_id, None)
        t_started = self._started.pop(run_id, None)

        def _store(session: Any) -> None:
            row = session.get(RunRow, run_id)
            if row is None:
                return
            row.status = result.status
            row.reason = result.reason
            row.finished_at = utcnow()
            if t_started is not None:
                row.wall_duration_s = time.monotonic() - t_started
            row.summary = result.summary
            row.events = result.events
            row.signals_file = result.signals_file
            row.n_samples = result.n_samples
            row.sim_duration_s = result.sim_duration_s
            # a cancelled, tripped or failed run keeps how far it got
            row.progress = 1.0 if result.status == "succeeded" else (last_progress[0] if last_progress else row.progress)
            session.add(row)
            for k, model in enumerate(result.models):
                session.add(ModelRow(id=f"{run_id}-{k}", run_id=run_id, name=str(model.get("name", "")), data=model))

        status = "failed"
        try:
            self.db.write(_store)
            status = result.status
        except Exception as exc:  # never leave a finished job looking "running"
            log.exception("storing the result of run %s failed", run_id)
            reason = f"the result could not be stored: {type(exc).__name__}: {exc}"[:2000]

            def _mark_failed(session: Any) -> None:
                row = session.get(RunRow, run_id)
                if row is not None:
                    row.status, row.finished_at, row.reason = "failed", utcnow(), reason
                    session.add(row)

            self.db.write(_mark_failed)
        finally:
            self.hub.publish_end(run_id, status)
