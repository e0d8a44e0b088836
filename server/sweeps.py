"""Sweep runs: expand the members, run them on an executor, store them as one run plus a member table.

A sweep is driven from a thread of the server (:class:`SweepRunner`): it writes every member
as ``queued`` into ``sweep_members``, hands the batches to the executor (the local pool, or
Dask when ``dask_scheduler`` is set) and stores each finished batch at once, so progress and
partial results are in the database while the sweep runs.  Cancel stops handing out work;
members not finished by then are stored ``cancelled``.  With ``keep_signals`` every member
also becomes a run of its own (kind of the base, ``rerun_of`` = the sweep) with its signals
file, which is what the Sweep page links each member to.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from collections.abc import Callable
from concurrent.futures import Executor
from typing import Any

from sqlalchemy import func, insert, update
from sqlmodel import col, select

from engine_core import (
    EngineCoreError,
    SweepConfig,
    SweepMemberResult,
    SweepSummary,
    expand_sweep,
    parse_run_config,
    sweep_batch_size,
    sweep_batches,
    sweep_summary,
)
from server.db import Database, RunRow, SweepMemberRow, update_run_row, utcnow
from server.errors import NotFound, ServiceUnavailable, WrongKind
from server.executors import DaskExecutor, LocalPoolExecutor, MemberExecutor, SweepCancelled
from server.hub import StreamHub
from server.settings import Settings
from server.storage import write_signals
from server.sweep_schemas import SweepMemberList, SweepMemberPublic
from server.version import code_version

log = logging.getLogger(__name__)


class _Active:
    def __init__(self, n_members: int) -> None:
        self.cancel = threading.Event()
        self.n_members = n_members
        self.n_done = 0
        self.thread: threading.Thread | None = None


class SweepRunner:
    """Starts, cancels and reports sweep runs (at most ``max_sweeps`` at once)."""

    def __init__(self, settings: Settings, db: Database, hub: StreamHub, pool: Callable[[], Executor]) -> None:
        self.settings = settings
        self.db = db
        self.hub = hub
        self._pool = pool
        self._lock = threading.Lock()
        self._active: dict[str, _Active] = {}
        self._dask: DaskExecutor | None = None

    # --- executor ---------------------------------------------------------------------------
    def executor(self) -> MemberExecutor:
        """Dask when a scheduler is configured (one client, made on first use), else the local pool."""
        if not self.settings.dask_scheduler:
            return LocalPoolExecutor(self._pool, self.settings.max_workers)
        with self._lock:
            if self._dask is None:
                self._dask = DaskExecutor(self.settings.dask_scheduler)
            return self._dask

    # --- API --------------------------------------------------------------------------------
    def submit(self, run_id: str, config_doc: dict[str, Any]) -> None:
        config = parse_run_config(config_doc, max_duration_s=float("inf"))
        assert isinstance(config, SweepConfig)
        members = expand_sweep(config, validate=False)  # validated when the run was posted
        active = _Active(len(members))
        with self._lock:
            self._active[run_id] = active
        rows = [
            {
                "sweep_id": run_id,
                "member_index": m.index,
                "inputs": m.inputs,
                "status": "queued",
                "reason": "",
                "metrics": {},
                "wall_s": None,
                "run_id": None,
            }
            for m in members
        ]
        self.db.write(lambda s: s.execute(insert(SweepMemberRow), rows))
        active.thread = threading.Thread(
            target=self._drive, args=(run_id, config, members, active), name=f"sweep-{run_id[:8]}", daemon=True
        )
        active.thread.start()

    def cancel(self, run_id: str) -> bool:
        with self._lock:
            active = self._active.get(run_id)
        if active is None:
            return False
        active.cancel.set()
        return True

    def progress(self, run_id: str) -> tuple[float, str] | None:
        active = self._active.get(run_id)
        if active is None:
            return None
        return active.n_done / max(1, active.n_members), f"{active.n_done} of {active.n_members} members"

    def active_count(self) -> int:
        with self._lock:
            return len(self._active)

    def shutdown(self) -> None:
        with self._lock:
            actives = list(self._active.values())
        for a in actives:
            a.cancel.set()
        for a in actives:
            if a.thread is not None:
                a.thread.join(timeout=30)
        if self._dask is not None:
            self._dask.close()

    def members(self, run_id: str, *, status: str | None, limit: int, offset: int) -> SweepMemberList:
        """A page of a sweep's members, in member order."""
        with self.db.read() as session:
            if self.db.shared:  # PostgreSQL: count and page from one snapshot while the driver writes members
                session.connection(execution_options={"isolation_level": "REPEATABLE READ"})
            row = session.get(RunRow, run_id)
            if row is None or row.deleted_at is not None:  # a deleted sweep is gone for readers, as its run is
                raise NotFound(f"no run with id {run_id!r}", field="id")
            if row.kind != "sweep":
                raise WrongKind(run_id, row.kind, "sweep")
            conds: list[Any] = [SweepMemberRow.sweep_id == run_id]
            if status:
                conds.append(SweepMemberRow.status == status)
            total = session.exec(select(func.count()).select_from(SweepMemberRow).where(*conds)).one()
            stmt = select(SweepMemberRow).where(*conds).order_by(col(SweepMemberRow.member_index)).offset(offset).limit(limit)
            items = [
                SweepMemberPublic(
                    index=m.member_index,
                    inputs=m.inputs,
                    status=m.status,  # type: ignore[arg-type]
                    reason=m.reason,
                    metrics=m.metrics,
                    wall_s=m.wall_s,
                    run_id=m.run_id,
                )
                for m in session.exec(stmt).all()
            ]
        return SweepMemberList(sweep_id=run_id, items=items, total=int(total), limit=limit, offset=offset)

    # --- the driver thread ------------------------------------------------------------------
    def _drive(self, run_id: str, config: SweepConfig, members: list[Any], active: _Active) -> None:
        t0 = time.monotonic()
        results: list[SweepMemberResult] = []
        status, reason, executor_name = "succeeded", "", "local"
        try:
            self._mark_running(run_id)
            executor = self.executor()
            executor_name = executor.name
            size = config.batch_size or sweep_batch_size(len(members), executor.n_workers())

            def on_results(batch: list[SweepMemberResult]) -> None:
                self._store_members(run_id, config, members, batch)
                results.extend(batch)
                active.n_done = len(results)
                self.hub.publish_status(run_id, "running", active.n_done / max(1, active.n_members))

            executor.run(
                dict(config.base),
                sweep_batches(members, size),
                config.keep_signals,
                on_results=on_results,
                should_cancel=active.cancel.is_set,
            )
            if active.cancel.is_set():
                status, reason = "cancelled", f"cancelled by request after {len(results)} of {len(members)} members"
            elif results and all(r.status == "failed" for r in results):
                status, reason = "failed", f"every member failed; the first: {results[0].reason}"
        except SweepCancelled as exc:
            status, reason = "cancelled", str(exc)
        except (EngineCoreError, OSError, ServiceUnavailable) as exc:
            status, reason = "failed", f"{type(exc).__name__}: {exc}"
        except Exception as exc:
            log.exception("sweep %s failed", run_id)
            status, reason = "failed", f"{type(exc).__name__}: {exc}"
        finally:
            wall_s = time.monotonic() - t0
            rate = len(results) / wall_s if wall_s > 0 else 0.0
            summary = sweep_summary(config, results, len(members)).model_copy(
                update={"executor": executor_name, "wall_s": wall_s, "members_per_s": rate}
            )
            try:
                self._finish(run_id, status, reason, summary, wall_s, len(results) / max(1, len(members)))
            finally:
                with self._lock:
                    self._active.pop(run_id, None)
                self.hub.publish_end(run_id, status)

    def _creator(self, run_id: str) -> str:
        """Who created sweep ``run_id`` (its member runs are theirs)."""
        with self.db.read() as session:
            row = session.get(RunRow, run_id)
        return "" if row is None else row.created_by

    def _mark_running(self, run_id: str) -> None:
        self.db.update_run(run_id, only_if_status=("queued",), status="running", started_at=utcnow())
        self.hub.publish_status(run_id, "running", 0.0)

    def _store_members(self, run_id: str, config: SweepConfig, members: list[Any], batch: list[SweepMemberResult]) -> None:
        member_runs: dict[int, dict[str, Any]] = {}
        if config.keep_signals:
            created_by = self._creator(run_id)
            for r in batch:
                signals = write_signals(self.settings.signals_dir, uuid.uuid4().hex, r.channels) if r.channels else None
                member_runs[r.index] = self._member_run(run_id, config, members[r.index], r, signals, created_by)

        def _do(session: Any) -> None:
            if member_runs:
                session.execute(insert(RunRow), list(member_runs.values()))
            for r in batch:
                own = member_runs.get(r.index)
                session.execute(
                    update(SweepMemberRow)
                    .where(col(SweepMemberRow.sweep_id) == run_id, col(SweepMemberRow.member_index) == r.index)
                    .values(
                        status=r.status,
                        reason=r.reason[:2000],
                        metrics=r.metrics,
                        wall_s=r.wall_s,
                        run_id=own["id"] if own else None,
                    )
                )

        self.db.write(_do)

    def _member_run(
        self, sweep_id: str, config: SweepConfig, member: Any, r: SweepMemberResult, signals: str | None, created_by: str
    ) -> dict[str, Any]:
        now = utcnow()
        n = len(r.channels["time_s"]) if r.channels and "time_s" in r.channels else 0
        return {
            "id": uuid.uuid4().hex,
            "kind": member.doc["kind"],
            "status": r.status,
            "label": f"{config.label or 'sweep'} #{r.index}"[:200],
            "notes": "",
            "config": member.doc,
            "seed": int(member.doc.get("seed", 0)),
            "code_version": code_version(),
            "rerun_of": None,  # a member is not a rerun: it names its sweep
            "sweep_id": sweep_id,
            "created_by": created_by,
            "created_at": now,
            "started_at": now,
            "finished_at": now,
            "wall_duration_s": r.wall_s,
            "progress": 1.0,
            "progress_message": "",
            "reason": r.reason,
            "summary": r.summary,
            "events": [],
            "signals_file": signals,
            "signals_bytes": (self.settings.signals_dir / signals).stat().st_size if signals else 0,
            "n_samples": n,
            "sim_duration_s": float(r.channels["time_s"][-1]) if r.channels and n else 0.0,
        }

    def _finish(self, run_id: str, status: str, reason: str, summary: SweepSummary, wall_s: float, progress: float) -> None:
        def _do(session: Any) -> None:
            session.execute(
                update(SweepMemberRow)
                .where(col(SweepMemberRow.sweep_id) == run_id, col(SweepMemberRow.status) == "queued")
                .values(
                    status="cancelled" if status == "cancelled" else "failed",
                    reason="the sweep was cancelled first" if status == "cancelled" else reason[:2000],
                )
            )
            update_run_row(
                session,
                run_id,
                {
                    "status": status,
                    "reason": reason[:2000],
                    "summary": summary.model_dump(),
                    "finished_at": utcnow(),
                    "wall_duration_s": wall_s,
                    "progress": 1.0 if status == "succeeded" else progress,
                },
            )

        self.db.write(_do)
