"""Where a sweep's members run: one executor interface, two back ends.

:class:`LocalPoolExecutor` (the embedded default) sends member batches to the server's own
worker pool (the processes batch jobs run in, already warm); :class:`DaskExecutor` sends them
to a ``dask.distributed`` cluster (``ENGINEBENCH_DASK_SCHEDULER``), whose workers are warmed
up by a worker plugin and which re-runs the batches of a worker that dies.  Both run
:func:`engine_core.sweep.prepare_sweep` once on a worker (for a cruise base, the controller design)
and then :func:`engine_core.sweep.run_sweep_members` per batch, reporting finished batches through
``on_results`` and stopping early once ``should_cancel`` says so.  Everything above (progress,
cancel, storing results) is the same for both.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import time
from collections.abc import Callable
from typing import Any, Protocol

from engine_core import SweepMember, SweepMemberResult, prepare_sweep, run_sweep_members

log = logging.getLogger(__name__)

#: How often a waiting executor checks for cancellation [s].
CANCEL_POLL_S = 0.2
#: How often the Dask executor looks for finished batches [s].
DASK_POLL_S = 0.02
#: Times Dask re-runs a batch that raised or whose worker died.
DASK_RETRIES = 3

OnResults = Callable[[list[SweepMemberResult]], None]
ShouldCancel = Callable[[], bool]


class SweepCancelled(Exception):
    """The sweep was cancelled while its shared preparation ran."""


class MemberExecutor(Protocol):
    """Runs a sweep's member batches somewhere."""

    name: str

    def n_workers(self) -> int:
        """Workers members can run on at once."""
        ...

    def run(
        self,
        base: dict[str, Any],
        batches: list[list[SweepMember]],
        keep_signals: bool,
        *,
        on_results: OnResults,
        should_cancel: ShouldCancel,
    ) -> None:
        """Prepare once, run every batch; returns when all are done or once cancelled."""
        ...

    def close(self) -> None: ...


class LocalPoolExecutor:
    """Batches on the server's process pool (``max_workers`` processes)."""

    name = "local"

    def __init__(self, pool: Callable[[], cf.Executor], n_workers: int) -> None:
        self._pool = pool  # the job runner's pool, looked up each time (it is replaced if it breaks)
        self._n = n_workers

    def n_workers(self) -> int:
        return self._n

    def run(
        self,
        base: dict[str, Any],
        batches: list[list[SweepMember]],
        keep_signals: bool,
        *,
        on_results: OnResults,
        should_cancel: ShouldCancel,
    ) -> None:
        pool = self._pool()
        prepared = _wait_one(pool.submit(prepare_sweep, base), should_cancel)
        futures = {pool.submit(run_sweep_members, prepared, b, keep_signals): b for b in batches}
        pending = set(futures)
        try:
            while pending:
                if should_cancel():
                    return
                done, pending = cf.wait(pending, timeout=CANCEL_POLL_S, return_when=cf.FIRST_COMPLETED)
                for f in done:
                    try:
                        on_results(f.result())
                    except cf.process.BrokenProcessPool as exc:
                        on_results([_failed(m, f"the worker process died: {exc}") for m in futures[f]])
        finally:
            for f in pending:
                f.cancel()

    def close(self) -> None:
        """The pool belongs to the job runner; nothing to close here."""


class DaskExecutor:
    """Batches on a Dask cluster; its client is made once and kept (warm workers, one connection)."""

    name = "dask"

    def __init__(self, scheduler_address: str, *, timeout_s: float = 20.0) -> None:
        from distributed import Client

        from server.dask_plugin import WarmUpPlugin

        self.address = scheduler_address
        self.client = Client(scheduler_address, timeout=timeout_s, set_as_default=False)
        self.client.register_plugin(WarmUpPlugin(), name="enginebench-warm-up")

    def n_workers(self) -> int:
        return max(1, sum(w.get("nthreads", 1) for w in self.client.scheduler_info()["workers"].values()))

    def run(
        self,
        base: dict[str, Any],
        batches: list[list[SweepMember]],
        keep_signals: bool,
        *,
        on_results: OnResults,
        should_cancel: ShouldCancel,
    ) -> None:
        prepared = self.client.submit(prepare_sweep, base, pure=False, retries=DASK_RETRIES)
        futures = {
            self.client.submit(run_sweep_members, prepared, b, keep_signals, pure=False, retries=DASK_RETRIES): b for b in batches
        }
        pending = set(futures)
        try:
            while pending:
                if should_cancel():
                    return
                done = {f for f in pending if f.done()}
                if not done:
                    time.sleep(DASK_POLL_S)
                    continue
                pending -= done
                for f in done:
                    try:
                        on_results(f.result())
                    except Exception as exc:  # retries used up: the members fail, the sweep goes on
                        log.warning("a sweep batch failed on Dask: %s", exc)
                        on_results([_failed(m, f"failed on the Dask cluster: {type(exc).__name__}: {exc}") for m in futures[f]])
        finally:
            self.client.cancel([*pending, prepared], force=True)

    def close(self) -> None:
        self.client.close()


def _wait_one(future: cf.Future[Any], should_cancel: ShouldCancel) -> Any:
    while True:
        if should_cancel():
            future.cancel()
            raise SweepCancelled("cancelled during the shared preparation")
        try:
            return future.result(timeout=CANCEL_POLL_S)
        except cf.TimeoutError:
            continue


def _failed(member: SweepMember, reason: str) -> SweepMemberResult:
    return SweepMemberResult(member.index, "failed", reason, {}, 0.0)
