"""Code that runs inside a simulation worker process.

The pool starts workers with :func:`init_worker`, which receives the shared message queue
(worker → server: :class:`Started`, :class:`Progress`, :class:`Samples`, :class:`Event` and
finally :class:`Finished` messages, in order) and the shared cancel-flag array, and warms the compiled simulator up.
:func:`run_job` runs one config, decimates chunks for the stream here (so only ~100 Hz
crosses the process boundary), writes the full-resolution signals file itself (atomic)
and reports the result through the queue.  The worker never touches the database.
"""

from __future__ import annotations

import os
import signal
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from engine_core import AnyRunConfig, ConfigError, FlagEvents, execute, parse_run_config
from server.decimate import rate_decimate
from server.hub import jsonable
from server.storage import file_sha256, write_signals

_queue: Any = None
_cancel: Any = None
_parent_pid: int = 0

#: Samples are shipped to the server at most this often [s].
SHIP_PERIOD_S = 0.05
#: A worker checks this often whether its server is still alive [s].
PARENT_POLL_S = 0.5


@dataclass(frozen=True)
class JobSpec:
    run_id: str
    slot: int
    config: dict[str, Any]
    signals_dir: str
    max_duration_s: float
    time_limit_s: float
    max_realtime_factor: float
    stream_rate_hz: float


@dataclass(frozen=True)
class Started:
    """The worker began the run at ``wall_time`` (Unix time [s])."""

    run_id: str
    wall_time: float


@dataclass(frozen=True)
class Progress:
    """How far the run is (0-1) and what it is doing."""

    run_id: str
    fraction: float
    message: str


@dataclass(frozen=True)
class Samples:
    """Newest signal samples, decimated for the stream: named 1-D channels of equal length."""

    run_id: str
    channels: dict[str, np.ndarray]


@dataclass(frozen=True)
class Event:
    """A limit episode the run hit (``{"time_s", "kind", "message"}``)."""

    run_id: str
    event: dict[str, Any]


@dataclass(frozen=True)
class Finished:
    """The run's outcome; always the last message of a job."""

    run_id: str
    result: JobResult


#: What a worker sends its server, in this order per job: Started, then Progress / Samples / Event, then Finished.
WorkerMessage = Started | Progress | Samples | Event | Finished


@dataclass
class JobResult:
    run_id: str
    status: str
    reason: str
    summary: dict[str, Any] = field(default_factory=dict)
    events: list[dict[str, Any]] = field(default_factory=list)
    models: list[dict[str, Any]] = field(default_factory=list)
    signals_file: str | None = None
    signals_sha256: str | None = None
    signals_bytes: int = 0
    n_samples: int = 0
    sim_duration_s: float = 0.0


def warm_up() -> None:
    """Compile (or load the cached compile of) the simulator with a 10 ms run."""
    execute(_batch_config({"kind": "bench", "duration_s": 0.01}, 1.0))


def _batch_config(doc: dict[str, Any], max_duration_s: float) -> AnyRunConfig:
    config = parse_run_config(doc, max_duration_s=max_duration_s)
    if config.kind == "live":
        raise ConfigError("kind", "live sessions run in the server, not in the worker pool")
    return config


def _exit_with_parent(parent_pid: int) -> None:
    """Watchdog thread: end this worker at once when the server process is gone (even after ``kill -9``)."""
    while True:
        time.sleep(PARENT_POLL_S)
        if os.getppid() != parent_pid:
            os._exit(0)


def init_worker(queue: Any, cancel_flags: Any, do_warm_up: bool, nice: int = 0) -> None:
    """Pool initializer: lower the CPU priority, watch the server, keep the shared handles, then warm up.

    The workers run at ``nice`` above the server, so the API's threads win the CPU whenever they
    have work (reading the history stays fast while jobs run).  A server killed with SIGKILL cannot
    stop its workers, and an idle worker blocks on the call queue, which other workers keep open;
    the watchdog thread notices the new parent (init or a subreaper) and exits.
    """
    global _queue, _cancel, _parent_pid
    _queue, _cancel, _parent_pid = queue, cancel_flags, os.getppid()
    # Ctrl+C or a SIGTERM to the process group stops the server, which stops its jobs (stored as
    # a shutdown) and then its pool; a worker ended by the same signal would fail its job instead.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if nice:
        os.nice(nice)
    # one BLAS thread per worker: the pool has a process per core, and the numerics' matrices are small
    # (engine_core._blas); a multithreaded BLAS in each process only contends for the same cores
    threadpool_limits(limits=1, user_api="blas")
    threading.Thread(target=_exit_with_parent, args=(_parent_pid,), name="parent-watchdog", daemon=True).start()
    if do_warm_up:
        warm_up()


def ping() -> int:
    """A no-op task used to start (and thereby warm) every worker at server start."""
    return os.getpid()


def run_job(spec: JobSpec) -> str:
    """Run one job; every outcome, including an exception, is reported as a ``result`` message."""
    try:
        result = _run(spec)
    except Exception as exc:  # report any failure with its reason rather than losing it
        traceback.print_exc()
        result = JobResult(spec.run_id, "failed", f"{type(exc).__name__}: {exc}")
    _queue.put(Finished(spec.run_id, result))
    return result.status


def _run(spec: JobSpec) -> JobResult:
    config = _batch_config(spec.config, spec.max_duration_s)
    t_start = time.monotonic()
    _queue.put(Started(spec.run_id, time.time()))
    why: dict[str, str] = {}
    pending: list[dict[str, np.ndarray]] = []
    state = {"last_ship": t_start, "last_progress": 0.0}
    flag_events = FlagEvents()

    def should_cancel() -> bool:
        if _cancel[spec.slot]:
            why["reason"] = "cancelled by request"
            return True
        if os.getppid() != _parent_pid:  # the server died: stop rather than run orphaned
            why["reason"] = "the server stopped"
            return True
        if time.monotonic() - t_start > spec.time_limit_s:
            why["timeout"] = f"exceeded the job time limit of {spec.time_limit_s:g} s"
            return True
        return False

    def ship(force: bool = False) -> None:
        now = time.monotonic()
        if pending and (force or now - state["last_ship"] >= SHIP_PERIOD_S):
            names = pending[0].keys()
            block = {n: np.concatenate([b[n] for b in pending]) for n in names}
            pending.clear()
            _queue.put(Samples(spec.run_id, block))
            state["last_ship"] = now

    def on_chunk(channels: dict[str, np.ndarray]) -> None:
        t = channels.get("time_s")
        if t is None or not len(t):
            return
        if "flags" in channels:
            for e in flag_events.feed(t, channels["flags"]):
                _queue.put(Event(spec.run_id, jsonable(e)))
        pending.append(rate_decimate(channels, spec.stream_rate_hz))
        ship()
        if spec.max_realtime_factor > 0:
            target = t_start + float(t[-1]) / spec.max_realtime_factor
            while (delay := target - time.monotonic()) > 0 and not should_cancel():
                ship(force=True)
                time.sleep(min(delay, 0.05))

    def on_progress(fraction: float, message: str) -> None:
        now = time.monotonic()
        if now - state["last_progress"] >= 0.2 or fraction >= 1.0:
            state["last_progress"] = now
            _queue.put(Progress(spec.run_id, float(fraction), message))

    outcome = execute(config, on_chunk=on_chunk, on_progress=on_progress, should_cancel=should_cancel)
    ship(force=True)
    status, reason = outcome.status, outcome.reason
    if status == "cancelled" and "timeout" in why:
        status, reason = "failed", why["timeout"]
    elif status == "cancelled" and "reason" in why:
        reason = f"{why['reason']} ({reason})" if reason else why["reason"]
    signals_file = signals_sha256 = None
    signals_bytes = 0
    n = len(outcome.channels.get("time_s", ()))
    # orphaned (the server died): nobody will store the run, which the next start marks interrupted,
    # and the group's SIGKILL could cut the write short, so nothing is written
    if n and os.getppid() == _parent_pid:
        signals_file = write_signals(Path(spec.signals_dir), spec.run_id, outcome.channels)
        signals_sha256 = file_sha256(Path(spec.signals_dir) / signals_file)
        signals_bytes = (Path(spec.signals_dir) / signals_file).stat().st_size
    t = outcome.channels.get("time_s")
    return JobResult(
        run_id=spec.run_id,
        status=status,
        reason=reason,
        summary=jsonable(dict(outcome.summary)),
        events=[jsonable(dict(e)) for e in outcome.events],
        models=[jsonable(dict(m)) for m in outcome.models],
        signals_file=signals_file,
        signals_sha256=signals_sha256,
        signals_bytes=signals_bytes,
        n_samples=n,
        sim_duration_s=float(t[-1] + (t[1] - t[0])) if t is not None and n > 1 else 0.0,
    )
