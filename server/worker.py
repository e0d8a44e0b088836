"""Code that runs inside a simulation worker process.

The pool starts workers with :func:`init_worker`, which receives the shared message queue
(worker → server: ``started``, ``progress``, ``samples``, ``event`` and finally ``result``
messages, in order) and the shared cancel-flag array, and warms the compiled simulator up.
:func:`run_job` runs one config, decimates chunks for the stream here (so only ~100 Hz
crosses the process boundary), writes the full-resolution signals file itself (atomic)
and reports the result through the queue.  The worker never touches the database.
"""

from __future__ import annotations

import os
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from engine_core.config import AnyRunConfig, parse_run_config
from engine_core.errors import ConfigError
from engine_core.runs import execute
from engine_core.simulation import FlagEvents
from server.decimate import rate_decimate
from server.hub import jsonable
from server.storage import write_signals

_queue: Any = None
_cancel: Any = None
_parent_pid: int = 0

#: Samples are shipped to the server at most this often [s].
SHIP_PERIOD_S = 0.05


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


@dataclass
class JobResult:
    run_id: str
    status: str
    reason: str
    summary: dict[str, Any] = field(default_factory=dict)
    events: list[dict[str, Any]] = field(default_factory=list)
    models: list[dict[str, Any]] = field(default_factory=list)
    signals_file: str | None = None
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


def init_worker(queue: Any, cancel_flags: Any, do_warm_up: bool) -> None:
    """Pool initializer: keep the shared handles, then warm up."""
    global _queue, _cancel, _parent_pid
    _queue, _cancel, _parent_pid = queue, cancel_flags, os.getppid()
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
    _queue.put(("result", spec.run_id, result))
    return result.status


def _run(spec: JobSpec) -> JobResult:
    config = _batch_config(spec.config, spec.max_duration_s)
    t_start = time.monotonic()
    _queue.put(("started", spec.run_id, time.time()))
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
            _queue.put(("samples", spec.run_id, block))
            state["last_ship"] = now

    def on_chunk(channels: dict[str, np.ndarray]) -> None:
        t = channels.get("time_s")
        if t is None or not len(t):
            return
        if "flags" in channels:
            for e in flag_events.feed(t, channels["flags"]):
                _queue.put(("event", spec.run_id, jsonable(e)))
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
            _queue.put(("progress", spec.run_id, float(fraction), message))

    outcome = execute(config, on_chunk=on_chunk, on_progress=on_progress, should_cancel=should_cancel)
    ship(force=True)
    status, reason = outcome.status, outcome.reason
    if status == "cancelled" and "timeout" in why:
        status, reason = "failed", why["timeout"]
    elif status == "cancelled" and "reason" in why:
        reason = f"{why['reason']} ({reason})" if reason else why["reason"]
    signals_file = None
    n = len(outcome.channels.get("time_s", ()))
    if n:
        signals_file = write_signals(Path(spec.signals_dir), spec.run_id, outcome.channels)
    t = outcome.channels.get("time_s")
    return JobResult(
        run_id=spec.run_id,
        status=status,
        reason=reason,
        summary=jsonable(dict(outcome.summary)),
        events=[jsonable(dict(e)) for e in outcome.events],
        models=[jsonable(dict(m)) for m in outcome.models],
        signals_file=signals_file,
        n_samples=n,
        sim_duration_s=float(t[-1] + (t[1] - t[0])) if t is not None and n > 1 else 0.0,
    )
