"""Run service: the one place routes call into (create, query, annotate, control, export).

Routes parse the request and call one method here; the service validates against the
domain (engine_core config parsing, run state), reads on its own sessions, writes through
the database's single writer path and raises :mod:`server.errors` exceptions.
"""

from __future__ import annotations

import io
import json
import uuid
from collections.abc import Iterator
from datetime import datetime
from typing import Any

import numpy as np
from sqlalchemy import func, or_
from sqlmodel import col, select

from engine_core import __version__
from engine_core.config import LiveConfig, parse_run_config
from engine_core.plant.layout import CHANNEL_UNITS, CHANNELS
from engine_core.runs import rows_to_channels
from server import schemas as S
from server.db import ACTIVE_STATUSES, Database, ModelRow, RunRow
from server.decimate import minmax_decimate, window
from server.errors import Conflict, NotFound, Unprocessable
from server.hub import StreamHub
from server.jobs import JobRunner
from server.live import LiveManager
from server.settings import Settings
from server.storage import SignalStore, channel_units
from server.version import code_version

_SORTS: dict[str, Any] = {
    "created_at": col(RunRow.created_at).asc(),
    "-created_at": col(RunRow.created_at).desc(),
    "duration": col(RunRow.sim_duration_s).asc(),
    "-duration": col(RunRow.sim_duration_s).desc(),
    "wall_duration": col(RunRow.wall_duration_s).asc(),
    "-wall_duration": col(RunRow.wall_duration_s).desc(),
}


def _summary(row: RunRow, progress: tuple[float, str] | None = None) -> S.RunSummary:
    return S.RunSummary(
        id=row.id, kind=row.kind, status=row.status, label=row.label, seed=row.seed, created_at=row.created_at,
        started_at=row.started_at, finished_at=row.finished_at, wall_duration_s=row.wall_duration_s,
        sim_duration_s=row.sim_duration_s, progress=progress[0] if progress else row.progress, reason=row.reason,
        n_samples=row.n_samples, rerun_of=row.rerun_of,
    )


def _model_summary(m: ModelRow) -> S.ModelSummary:
    return S.ModelSummary(id=m.id, run_id=m.run_id, name=m.name, created_at=m.created_at)


class RunService:
    """Facade over storage, the job runner and the live manager."""

    def __init__(self, settings: Settings, db: Database, hub: StreamHub, jobs: JobRunner, live: LiveManager) -> None:
        self.settings = settings
        self.db = db
        self.hub = hub
        self.jobs = jobs
        self.live = live
        self.store = SignalStore(settings.signals_dir)

    # --- create -------------------------------------------------------------------------
    def create(self, doc: Any, *, rerun_of: str | None = None) -> S.RunCreated:
        """Validate a run document, store it and start it (pool job, or live session)."""
        config = parse_run_config(doc, max_duration_s=self.settings.max_run_duration_s)
        canonical = config.model_dump(mode="json")
        is_live = isinstance(config, LiveConfig)
        (self.live if is_live else self.jobs).check_capacity()
        run_id = uuid.uuid4().hex
        row = RunRow(
            id=run_id, kind=config.kind, status="queued", label=config.label, config=canonical, seed=config.seed,
            code_version=code_version(), rerun_of=rerun_of,
        )
        self.db.write(lambda s: s.add(row))
        self.hub.open(run_id)
        try:
            if is_live:
                assert isinstance(config, LiveConfig)
                self.live.start(run_id, config)
            else:
                self.jobs.submit(run_id, canonical)
        except Exception as exc:
            self._fail_unstarted(run_id, str(exc))
            raise
        return S.RunCreated(
            id=run_id, kind=config.kind, status=row.status, url=f"/api/runs/{run_id}", stream_url=f"/api/runs/{run_id}/stream"
        )

    def _fail_unstarted(self, run_id: str, reason: str) -> None:
        def _do(session: Any) -> None:
            row = session.get(RunRow, run_id)
            if row is not None:
                row.status, row.reason = "failed", reason
                session.add(row)

        self.db.write(_do)
        self.hub.publish_end(run_id, "failed")

    def rerun(self, run_id: str) -> S.RunCreated:
        """A new run with the same config (and therefore seed)."""
        row = self._row(run_id)
        return self.create(row.config, rerun_of=run_id)

    # --- read ---------------------------------------------------------------------------
    def _row(self, run_id: str) -> RunRow:
        with self.db.read() as session:
            row = session.get(RunRow, run_id)
        if row is None:
            raise NotFound(f"no run with id {run_id!r}", field="id")
        return row

    def list(
        self,
        *,
        kind: str | None,
        status: str | None,
        created_after: datetime | None,
        created_before: datetime | None,
        q: str | None,
        limit: int,
        offset: int,
        sort: str,
    ) -> S.RunList:
        """Shared history, filtered, sorted and paginated."""
        conds: list[Any] = []
        if kind:
            conds.append(RunRow.kind == kind)
        if status:
            conds.append(RunRow.status == status)
        if created_after:
            conds.append(col(RunRow.created_at) >= created_after)
        if created_before:
            conds.append(col(RunRow.created_at) <= created_before)
        if q:
            pattern = "%" + q.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_") + "%"
            conds.append(or_(col(RunRow.label).ilike(pattern, escape="\\"), col(RunRow.notes).ilike(pattern, escape="\\")))
        with self.db.read() as session:
            total = session.exec(select(func.count()).select_from(RunRow).where(*conds)).one()
            stmt = select(RunRow).where(*conds).order_by(_SORTS[sort], col(RunRow.id)).offset(offset).limit(limit)
            rows = session.exec(stmt).all()
        items = [_summary(r, self.jobs.progress(r.id)) for r in rows]
        return S.RunList(items=items, total=int(total), limit=limit, offset=offset)

    def get(self, run_id: str) -> S.RunPublic:
        """One run in full."""
        row = self._row(run_id)
        with self.db.read() as session:
            models = session.exec(select(ModelRow).where(ModelRow.run_id == run_id).order_by(col(ModelRow.id))).all()
        progress = self.jobs.progress(run_id)
        base = _summary(row, progress).model_dump()
        live = None
        live_run = self.live.get(run_id)
        events = row.events
        if live_run is not None:
            live = S.LiveInfo(lease_held=self.live.lease_held(run_id), demand=self.live.demand(run_id))
            with live_run.lock:
                events = [dict(e) for e in live_run.session.events]
        has_signals = row.signals_file is not None or row.status in ACTIVE_STATUSES
        return S.RunPublic(
            **base,
            notes=row.notes,
            config=row.config,
            code_version=row.code_version,
            progress_message=progress[1] if progress else row.progress_message,
            summary=row.summary,
            events=events,
            models=[_model_summary(m) for m in models],
            channels=[S.ChannelInfo(name=n, unit=u) for n, u in CHANNELS] if has_signals else [],
            live=live,
        )

    def annotate(self, run_id: str, update: S.RunUpdate) -> S.RunPublic:
        """Set label and/or notes."""

        def _do(session: Any) -> bool:
            row = session.get(RunRow, run_id)
            if row is None:
                return False
            if update.label is not None:
                row.label = update.label
            if update.notes is not None:
                row.notes = update.notes
            session.add(row)
            return True

        if not self.db.write(_do):
            raise NotFound(f"no run with id {run_id!r}", field="id")
        return self.get(run_id)

    def delete(self, run_id: str) -> None:
        """Remove a finished run, its models and its signals file."""
        row = self._row(run_id)
        if row.status in ACTIVE_STATUSES:
            raise Conflict(f"run {run_id} is {row.status}; cancel it first", field="status")

        def _do(session: Any) -> None:
            for m in session.exec(select(ModelRow).where(ModelRow.run_id == run_id)).all():
                session.delete(m)
            r = session.get(RunRow, run_id)
            if r is not None:
                session.delete(r)

        self.db.write(_do)
        if row.signals_file:
            self.store.delete(row.signals_file)

    # --- control ------------------------------------------------------------------------
    def cancel(self, run_id: str) -> S.RunStatusPublic:
        """Cancel a queued/running job (a live session is stopped)."""
        row = self._row(run_id)
        if row.status not in ACTIVE_STATUSES:
            raise Conflict(f"run {run_id} is already {row.status}", field="status")
        if self.live.get(run_id) is not None:
            self.live.stop(run_id, None, emergency=True)
        elif not self.jobs.cancel(run_id):
            raise Conflict(f"run {run_id} is not active in this server", field="status")
        return S.RunStatusPublic(id=run_id, status="cancelling")

    def _live_or_conflict(self, run_id: str) -> None:
        row = self._row(run_id)
        if row.kind != "live":
            raise Conflict(f"run {run_id} is a {row.kind} run, not a live session", field="kind")
        if self.live.get(run_id) is None:
            raise Conflict(f"live session {run_id} is {row.status}", field="status")

    def lease(self, run_id: str, token: str | None) -> S.LeasePublic:
        self._live_or_conflict(run_id)
        tok, _ = self.live.lease(run_id, token)
        return S.LeasePublic(token=tok, expires_in_s=self.settings.live_lease_s)

    def release(self, run_id: str, token: str | None) -> None:
        self._live_or_conflict(run_id)
        self.live.release(run_id, token)

    def command(self, run_id: str, token: str | None, cmd: S.LiveCommandIn) -> S.DemandPublic:
        self._live_or_conflict(run_id)
        return S.DemandPublic(**self.live.command(run_id, token, **cmd.model_dump()))

    def stop(self, run_id: str, token: str | None, *, emergency: bool) -> S.RunStatusPublic:
        self._live_or_conflict(run_id)
        self.live.stop(run_id, token, emergency=emergency)
        return S.RunStatusPublic(id=run_id, status="stopping")

    # --- signals ------------------------------------------------------------------------
    def _channels_of(self, row: RunRow) -> tuple[str, dict[str, np.ndarray]]:
        live_run = self.live.get(row.id)
        if live_run is not None:
            with live_run.lock:
                rows = live_run.session.rows()
            return "live", rows_to_channels(rows)
        if row.signals_file:
            try:
                return "stored", self.store.load(row.signals_file)
            except FileNotFoundError as exc:
                raise NotFound(f"the signals file of run {row.id} is missing", field="id") from exc
        hist = self.hub.history(row.id)
        if hist:
            return "stream", hist
        return "none", {}

    def signals(
        self, run_id: str, *, channels: str | None, t0: float | None, t1: float | None, max_points: int | None
    ) -> S.SignalsPublic:
        """Chosen channels over a time window, min/max-decimated to at most ``max_points``."""
        row = self._row(run_id)
        wanted = _parse_channels(channels)
        source, data = self._channels_of(row)
        limit = max_points or self.settings.signals_default_max_points
        if not data:
            return S.SignalsPublic(
                run_id=run_id, source="none", n_samples=0, decimated=False, t=[], channels={n: [] for n in wanted},
                units=channel_units(wanted),
            )
        t_all = data["time_s"]
        sl = window(t_all, t0, t1)
        t = t_all[sl]
        chosen = {n: np.asarray(data[n][sl], dtype=np.float64) for n in wanted if n in data}
        td, cd = minmax_decimate(t, chosen, limit)
        return S.SignalsPublic(
            run_id=run_id, source=source,  # type: ignore[arg-type]
            n_samples=len(t), decimated=len(td) < len(t),
            t=_tolist(td), channels={n: _tolist(v) for n, v in cd.items()}, units=channel_units(list(chosen)),
        )

    # --- export -------------------------------------------------------------------------
    def _finished_signals(self, run_id: str) -> tuple[RunRow, dict[str, np.ndarray]]:
        row = self._row(run_id)
        if row.status in ACTIVE_STATUSES:
            raise Conflict(f"run {run_id} is {row.status}; export it when it has finished", field="status")
        if not row.signals_file:
            raise NotFound(f"run {run_id} has no stored signals", field="id")
        _, data = self._channels_of(row)
        return row, data

    def export_csv(self, run_id: str) -> tuple[str, Iterator[bytes]]:
        """Wide CSV (one row per sample, units in the header) as a byte-chunk iterator."""
        row, data = self._finished_signals(run_id)
        names = [n for n, _ in CHANNELS if n in data] + [n for n in data if n not in CHANNEL_UNITS]

        def gen() -> Iterator[bytes]:
            yield (",".join(f"{n} [{CHANNEL_UNITS.get(n, '-')}]" for n in names) + "\n").encode()
            n = len(data["time_s"])
            step = 20_000
            for lo in range(0, n, step):
                block = np.column_stack([np.asarray(data[c][lo : lo + step], dtype=np.float64) for c in names])
                buf = io.StringIO()
                np.savetxt(buf, block, delimiter=",", fmt="%.9g")
                yield buf.getvalue().encode()

        return f"enginebench-{row.kind}-{run_id}.csv", gen()

    def export_parquet(self, run_id: str) -> tuple[str, bytes]:
        """Parquet file with units as field metadata and config + versions in the schema metadata."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        row, data = self._finished_signals(run_id)
        names = [n for n, _ in CHANNELS if n in data] + [n for n in data if n not in CHANNEL_UNITS]
        fields = [pa.field(n, pa.from_numpy_dtype(data[n].dtype), metadata={"unit": CHANNEL_UNITS.get(n, "-")}) for n in names]
        meta = {
            "enginebench.run_id": row.id,
            "enginebench.kind": row.kind,
            "enginebench.status": row.status,
            "enginebench.config": json.dumps(row.config),
            "enginebench.seed": str(row.seed),
            "enginebench.code_version": row.code_version,
            "enginebench.engine_core_version": __version__,
            "enginebench.units": json.dumps({n: CHANNEL_UNITS.get(n, "-") for n in names}),
        }
        table = pa.Table.from_arrays([pa.array(data[n]) for n in names], schema=pa.schema(fields, metadata=meta))
        sink = io.BytesIO()
        pq.write_table(table, sink, compression="zstd")
        return f"enginebench-{row.kind}-{run_id}.parquet", sink.getvalue()

    # --- models -------------------------------------------------------------------------
    def list_models(self, *, run_id: str | None, limit: int, offset: int) -> S.ModelList:
        conds = [ModelRow.run_id == run_id] if run_id else []
        with self.db.read() as session:
            total = session.exec(select(func.count()).select_from(ModelRow).where(*conds)).one()
            stmt = select(ModelRow).where(*conds).order_by(col(ModelRow.created_at).desc(), col(ModelRow.id))
            rows = session.exec(stmt.offset(offset).limit(limit)).all()
        return S.ModelList(items=[_model_summary(m) for m in rows], total=int(total))

    def get_model(self, model_id: str) -> S.ModelPublic:
        with self.db.read() as session:
            m = session.get(ModelRow, model_id)
        if m is None:
            raise NotFound(f"no model with id {model_id!r}", field="id")
        return S.ModelPublic(id=m.id, run_id=m.run_id, name=m.name, created_at=m.created_at, data=m.data)


def _parse_channels(channels: str | None) -> list[str]:
    if not channels:
        return [n for n, _ in CHANNELS]
    names = [c.strip() for c in channels.split(",") if c.strip()]
    unknown = [n for n in names if n not in CHANNEL_UNITS]
    if unknown:
        raise Unprocessable(f"unknown channel(s) {', '.join(unknown)}; allowed: {', '.join(CHANNEL_UNITS)}", field="channels")
    if "time_s" in names:
        names.remove("time_s")
    return names


def _tolist(v: np.ndarray) -> list[float | None]:
    if np.all(np.isfinite(v)):
        return list(v.tolist())
    return [float(x) if np.isfinite(x) else None for x in v]
