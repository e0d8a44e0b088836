"""Job runner: batch runs in a pool of worker processes, off the event loop.

Sweep runs are handed to :class:`~server.sweeps.SweepRunner`, whose members run on this same
pool (or on Dask); cancel, progress and shutdown cover both.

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
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from datetime import UTC, datetime
from typing import Any

from server.db import Database, ModelRow, update_run_row, utcnow
from server.errors import ServiceUnavailable
from server.hub import StreamHub
from server.settings import Settings
from server.sweeps import SweepRunner
from server.worker import (
    Event,
    Finished,
    JobResult,
    JobSpec,
    Progress,
    Samples,
    Started,
    WorkerMessage,
    init_worker,
    ping,
    run_job,
)

log = logging.getLogger(__name__)

#: Why a job whose worker process ended under it failed.
WORKER_DIED = "the worker process died"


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
        self._shutting_down = False
        self._free_slots = list(range(self._n_slots))
        self._jobs: dict[str, tuple[int, Future[str]]] = {}
        self._progress: dict[str, tuple[float, str]] = {}
        self._started: dict[str, float] = {}
        self._pool: ProcessPoolExecutor | None = None
        self._dispatcher: threading.Thread | None = None
        self.ready = threading.Event()
        #: Sweep runs: driven from threads here, members on this pool or on Dask.
        self.sweeps = SweepRunner(settings, db, hub, self._current_pool)
        #: Called (on the dispatcher thread) whenever a job slot frees up: replicas claim the next run.
        self.on_slot_free: Callable[[], Any] | None = None

    def _current_pool(self) -> ProcessPoolExecutor:
        assert self._pool is not None, "the job runner has not started"
        return self._pool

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
            initargs=(self._queue, self._cancel, self.settings.warm_up, self.settings.worker_nice_count),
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
        self.sweeps.shutdown()
        with self._lock:
            self._shutting_down = True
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
                raise ServiceUnavailable(
                    f"{self._n_slots} jobs are already queued or running; try again later",
                    retry_after_s=self.settings.retry_after_s,
                )

    def can_start_now(self) -> bool:
        """A worker is free (what a replica claims by: it never hoards runs another replica could start)."""
        with self._lock:
            return bool(self._free_slots) and len(self._jobs) + self.sweeps.active_count() < self.settings.max_workers

    def submit(self, run_id: str, config: dict[str, Any]) -> None:
        """Queue a stored run for execution."""
        if config.get("kind") == "sweep":
            self.sweeps.submit(run_id, config)
            return
        with self._lock:
            if not self._free_slots:
                raise ServiceUnavailable(
                    f"{self._n_slots} jobs are already queued or running; try again later",
                    retry_after_s=self.settings.retry_after_s,
                )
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
        if self.sweeps.cancel(run_id):
            return True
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
        return self._progress.get(run_id) or self.sweeps.progress(run_id)

    def worker_problem(self) -> str | None:
        """Why the worker pool cannot run jobs (broken, or a worker process gone), or ``None``."""
        pool = self._pool
        if pool is None:
            return "the worker pool is not started"
        if getattr(pool, "_broken", False):
            return f"the worker pool is broken: {pool._broken}"
        procs = dict(getattr(pool, "_processes", None) or {})
        dead = [pid for pid, proc in procs.items() if not proc.is_alive()]
        if dead:
            return f"worker process(es) {', '.join(map(str, dead))} died"
        return None

    def active_count(self) -> int:
        with self._lock:
            return len(self._jobs) + self.sweeps.active_count()

    # --- completion ---------------------------------------------------------------------
    def _on_future_done(self, run_id: str, future: Future[str]) -> None:
        if future.cancelled():
            return
        exc = future.exception()
        if exc is not None:  # the worker died (or could not report); its result message never came
            reason = WORKER_DIED if isinstance(exc, BrokenProcessPool) else f"{type(exc).__name__}: {exc}"
            self._finish(run_id, JobResult(run_id, "failed", reason))

    def _dispatch(self) -> None:
        while True:
            msg = self._queue.get()
            if msg is None:
                return
            try:
                self._handle(msg)
            except Exception:
                log.exception("failed to handle worker message %s", type(msg).__name__)

    def _handle(self, msg: WorkerMessage) -> None:
        match msg:
            case Samples(run_id, channels):
                self.hub.publish_samples(run_id, channels)
            case Event(run_id, event):
                self.hub.publish_event(run_id, event)
            case Progress(run_id, fraction, message):
                self._progress[run_id] = (fraction, message)
                self.hub.publish_status(run_id, "running", fraction)
            case Started(run_id, wall_time):
                self._started[run_id] = time.monotonic()
                started_at = datetime.fromtimestamp(wall_time, UTC)

                self.db.update_run(run_id, only_if_status=("queued",), status="running", started_at=started_at)
                self.hub.publish_status(run_id, "running", 0.0)
            case Finished(run_id, result):
                self._finish(run_id, result)

    def _finish(self, run_id: str, result: JobResult) -> None:
        with self._lock:
            entry = self._jobs.pop(run_id, None)
            if entry is None:
                return  # already finished (e.g. a result after the future failed)
            self._free_slots.append(entry[0])
            if self._shutting_down and (result.status == "cancelled" or result.reason == WORKER_DIED):
                # stopped by the shutdown (its worker told to stop, or ended with the server's process group), not by a user
                detail = result.reason.removeprefix("cancelled by request").strip().replace("cancelled at", "stopped at")
                result.status, result.reason = (
                    "shutdown",
                    f"the server shut down {'' if detail == WORKER_DIED else detail}".strip(),
                )
        last_progress = self._progress.pop(run_id, None)
        t_started = self._started.pop(run_id, None)

        fields: dict[str, Any] = {
            "status": result.status,
            "reason": result.reason,
            "finished_at": utcnow(),
            "summary": result.summary,
            "events": result.events,
            "signals_file": result.signals_file,
            "signals_sha256": result.signals_sha256,
            "signals_bytes": result.signals_bytes,
            "n_samples": result.n_samples,
            "sim_duration_s": result.sim_duration_s,
        }
        if t_started is not None:
            fields["wall_duration_s"] = time.monotonic() - t_started
        # a cancelled, tripped or failed run keeps how far it got
        if result.status == "succeeded":
            fields["progress"] = 1.0
        elif last_progress:
            fields["progress"] = last_progress[0]

        def _store(session: Any) -> None:
            row = update_run_row(session, run_id, fields)
            if row is None:
                return
            for k, model in enumerate(result.models):
                session.add(
                    ModelRow(
                        id=f"{run_id}-{k}", run_id=run_id, name=str(model.get("name", "")), data=model, created_by=row.created_by
                    )
                )

        status = "failed"
        try:
            self.db.write(_store)
            status = result.status
        except Exception as exc:  # never leave a finished job looking "running"
            log.exception("storing the result of run %s failed", run_id)
            reason = f"the result could not be stored: {type(exc).__name__}: {exc}"[:2000]

            self.db.update_run(run_id, status="failed", finished_at=utcnow(), reason=reason)
        finally:
            self.hub.publish_end(run_id, status)
            if self.on_slot_free is not None:
                try:
                    self.on_slot_free()
                except Exception:
                    log.exception("claiming the next run failed")
