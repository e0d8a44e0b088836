"""Run service: the one place routes call into (create, query, annotate, control, export).

Routes parse the request and call one method here; the service validates against the
domain (engine_core config parsing, run state), reads on its own sessions, writes through
the database's single writer path and raises :mod:`server.errors` exceptions.

The two hottest reads, the run list and one run, select only the columns their response
needs (the list never touches the config/summary/events JSON) through the database's
:class:`~server.db.FastReader` when there is one, keep what they fetched in a small cache
that any committed write invalidates, and have ``*_json`` variants for the async routes:
those run the query on the event loop (sub-millisecond) and move to a worker thread only if
it overruns a deadline, and return the response already serialised by pydantic.
"""

from __future__ import annotations

import builtins
import io
import json
import threading
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import numpy as np
from sqlalchemy import func, insert, or_
from sqlmodel import col, select
from starlette.concurrency import run_in_threadpool

from engine_core import __version__
from engine_core.config import LiveConfig, parse_run_config
from engine_core.plant.layout import CHANNEL_UNITS, CHANNELS
from engine_core.runs import rows_to_channels
from server import schemas as S
from server.db import ACTIVE_STATUSES, Database, FastReader, ModelRow, ReadTooSlow, RunRow, utcnow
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


_INSERT_RUN = insert(RunRow)

#: Columns of a list item (:class:`~server.schemas.RunSummary`), in this order.
_SUMMARY_COLS = (
    "id", "kind", "status", "label", "seed", "created_at", "started_at", "finished_at", "wall_duration_s",
    "sim_duration_s", "progress", "reason", "n_samples", "rerun_of",
)
_DATETIME_COLS = frozenset({"created_at", "started_at", "finished_at"})
#: Further columns of one run in full (:class:`~server.schemas.RunPublic`); the last three are JSON.
_DETAIL_COLS = ("notes", "code_version", "progress_message", "signals_file", "config", "summary", "events")
_JSON_COLS = frozenset({"config", "summary", "events"})
_SQL_SORTS = {
    "created_at": "created_at ASC",
    "-created_at": "created_at DESC",
    "duration": "sim_duration_s ASC",
    "-duration": "sim_duration_s DESC",
    "wall_duration": "wall_duration_s ASC",
    "-wall_duration": "wall_duration_s DESC",
}
#: A read run inline on the event loop is interrupted after this long and redone in a thread [s].
INLINE_READ_DEADLINE_S = 0.02
_CACHE_ENTRIES = 256
_CHANNEL_INFOS = [S.ChannelInfo(name=n, unit=u) for n, u in CHANNELS]


@dataclass
class _Fetched:
    """What one cached read fetched, plus its last serialised response and the overlay it had."""

    value: Any
    json: tuple[Any, bytes] | None = None


@dataclass(frozen=True)
class ListQuery:
    """The filters, order and page of ``GET /api/runs`` (hashable: a cache key)."""

    kind: str | None = None
    status: str | None = None
    created_after: datetime | None = None
    created_before: datetime | None = None
    q: str | None = None
    limit: int = 50
    offset: int = 0
    sort: str = "-created_at"

    def __post_init__(self) -> None:
        # a time without a zone (``2026-12-13T20:31`` or a bare date) is taken as UTC, the zone runs are stored in
        for name in ("created_after", "created_before"):
            value = getattr(self, name)
            if value is not None and value.tzinfo is None:
                object.__setattr__(self, name, value.replace(tzinfo=UTC))


def _summary(fields: dict[str, Any], progress: tuple[float, str] | None = None) -> S.RunSummary:
    values = {c: fields[c] for c in _SUMMARY_COLS}
    if progress:
        values["progress"] = progress[0]
    return S.RunSummary(**values)


def _model_fields(m: ModelRow) -> dict[str, Any]:
    """Id, name, type and operating point of a stored model, read from its document."""
    d = m.data if isinstance(m.data, dict) else {}
    op = d.get("operating_point") or {}
    u0 = (d.get("model") or {}).get("u_offset") if isinstance(d.get("model"), dict) else None
    throttle = op.get("throttle_deg", u0)
    return {"id": m.id, "run_id": m.run_id, "name": m.name, "created_at": m.created_at, "method": d.get("method"),
            "throttle_deg": None if throttle is None else float(throttle),
            "speed_rpm": None if op.get("speed_rpm") is None else float(op["speed_rpm"])}


def _model_summary(m: ModelRow) -> S.ModelSummary:
    return S.ModelSummary(**_model_fields(m))


class RunService:
    """Facade over storage, the job runner and the live manager."""

    def __init__(self, settings: Settings, db: Database, hub: StreamHub, jobs: JobRunner, live: LiveManager) -> None:
        self.settings = settings
        self.db = db
        self.hub = hub
        self.jobs = jobs
        self.live = live
        self.store = SignalStore(settings.signals_dir)
        self._cache: dict[tuple[Any, ...], _Fetched] = {}
        self._cache_gen = -1
        self._cache_lock = threading.Lock()

    # --- create -------------------------------------------------------------------------
    def create(self, doc: Any, *, rerun_of: str | None = None) -> S.RunCreated:
        """Validate a run document, store it and start it (pool job, or live session)."""
        config = parse_run_config(self._resolve_models(doc), max_duration_s=self.settings.max_run_duration_s)
        if getattr(config, "models", None):
            # a wrong set of stored models is a 422 now, not a failed run later; the analysis stack is
            # imported here, on this path only, so the web server does not load it at start-up
            from engine_core.studies import check_stored_models

            check_stored_models(config)
        canonical = config.model_dump(mode="json")
        is_live = isinstance(config, LiveConfig)
        (self.live if is_live else self.jobs).check_capacity()
        run_id = uuid.uuid4().hex
        # one Core INSERT with every column (the ORM unit of work and sqlmodel's __init__ cost ~4x more)
        values = {
            "id": run_id, "kind": config.kind, "status": "queued", "label": config.label, "notes": "", "config": canonical,
            "seed": config.seed, "code_version": code_version(), "rerun_of": rerun_of, "created_at": utcnow(),
            "started_at": None, "finished_at": None, "wall_duration_s": None, "progress": 0.0, "progress_message": "",
            "reason": "", "summary": {}, "events": [], "signals_file": None, "n_samples": 0, "sim_duration_s": 0.0,
        }
        self.db.write(lambda s: s.execute(_INSERT_RUN, values))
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
            id=run_id, kind=config.kind, status="queued", url=f"/api/runs/{run_id}", stream_url=f"/api/runs/{run_id}/stream"
        )

    def _resolve_models(self, doc: Any) -> Any:
        """Embed the stored models a validation or cruise run references by id (``model_ids``)."""
        if not (isinstance(doc, dict) and doc.get("kind") in ("validation", "cruise")):
            return doc
        if not doc.get("model_ids"):
            if doc.get("models"):
                raise Unprocessable("models is filled in by the server from model_ids; send the stored models' ids "
                                    "(GET /api/models) as model_ids", field="models")
            return doc
        ids = doc["model_ids"]
        if not isinstance(ids, list) or not all(isinstance(i, str) for i in ids):
            raise Unprocessable("model_ids must be a list of model ids (strings)", field="model_ids")
        models = []
        for k, model_id in enumerate(ids):
            try:
                models.append(self.get_model(model_id).data)
            except NotFound as exc:
                raise Unprocessable(f"no stored model with id {model_id!r}", field=f"model_ids.{k}") from exc
        from engine_core.studies import with_stored_models  # see create(): only on the stored-model path

        return with_stored_models(doc, models)

    def _fail_unstarted(self, run_id: str, reason: str) -> None:
        def _do(session: Any) -> None:
            row = session.get(RunRow, run_id)
            if row is not None:
                row.status, row.reason = "failed", reason
                session.add(row)

        self.db.write(_do)
        self.hub.publish_end(run_id, "failed")

    def rerun(self, run_id: str) -> S.RunCreated:
        """A new run with the same config (and therefore seed), under the run's current label."""
        row = self._row(run_id)
        return self.create({**row.config, "label": row.label}, rerun_of=run_id)

    # --- read ---------------------------------------------------------------------------
    def _row(self, run_id: str) -> RunRow:
        with self.db.read() as session:
            row = session.get(RunRow, run_id)
        if row is None:
            raise NotFound(f"no run with id {run_id!r}", field="id")
        return row

    def _cached(self, key: tuple[Any, ...], fetch: Any, *args: Any) -> _Fetched:
        """``fetch(*args)``, remembered until the next committed write."""
        gen = self.db.generation  # read before fetching: what is fetched is at least this new
        with self._cache_lock:
            if self._cache_gen != gen:
                self._cache.clear()
                self._cache_gen = gen
            hit: _Fetched | None = self._cache.get(key)
        if hit is not None:
            return hit
        value = _Fetched(fetch(*args))
        with self._cache_lock:
            if self._cache_gen == gen:
                if len(self._cache) >= _CACHE_ENTRIES:
                    self._cache.clear()
                self._cache[key] = value
        return value

    async def _read_inline(self, key: tuple[Any, ...], fetch: Any, *args: Any) -> _Fetched:
        """A cached read on the event loop (fast reader), or in a worker thread when it is slow or absent."""
        fast = self.db.fast
        if fast is not None:
            try:
                return self._cached(key, fetch, fast, INLINE_READ_DEADLINE_S, *args)
            except ReadTooSlow:
                pass
        return await run_in_threadpool(self._cached, key, fetch, fast, None, *args)

    # list ---------------------------------------------------------------------------------
    def _fetch_list(self, fast: FastReader | None, deadline_s: float | None, query: ListQuery) -> tuple[list[dict[str, Any]], int]:
        if fast is None:
            return self._fetch_list_orm(query)
        conds: list[str] = []
        params: list[Any] = []
        if query.kind:
            conds.append("kind = ?")
            params.append(query.kind)
        if query.status:
            conds.append("status = ?")
            params.append(query.status)
        if query.created_after:
            conds.append("created_at >= ?")
            params.append(fast.bind_datetime(query.created_after))
        if query.created_before:
            conds.append("created_at <= ?")
            params.append(fast.bind_datetime(query.created_before))
        if query.q:
            pattern = _like_pattern(query.q)
            conds.append("(lower(label) LIKE lower(?) ESCAPE '\\' OR lower(notes) LIKE lower(?) ESCAPE '\\')")
            params += [pattern, pattern]
        where = (" WHERE " + " AND ".join(conds)) if conds else ""
        cols = ", ".join(_SUMMARY_COLS)
        total_rows, rows = fast.queries(
            [
                (f"SELECT count(*) FROM runs{where}", params),
                (
                    f"SELECT {cols} FROM runs{where} ORDER BY {_SQL_SORTS[query.sort]}, id LIMIT ? OFFSET ?",
                    [*params, query.limit, query.offset],
                ),
            ],
            deadline_s=deadline_s,
        )
        parse = fast.parse_datetime
        items = [
            {c: (parse(v) if c in _DATETIME_COLS else v) for c, v in zip(_SUMMARY_COLS, r, strict=True)} for r in rows
        ]
        return items, int(total_rows[0][0])

    def _fetch_list_orm(self, query: ListQuery) -> tuple[list[dict[str, Any]], int]:
        conds: list[Any] = []
        if query.kind:
            conds.append(RunRow.kind == query.kind)
        if query.status:
            conds.append(RunRow.status == query.status)
        if query.created_after:
            conds.append(col(RunRow.created_at) >= query.created_after)
        if query.created_before:
            conds.append(col(RunRow.created_at) <= query.created_before)
        if query.q:
            pattern = _like_pattern(query.q)
            conds.append(or_(col(RunRow.label).ilike(pattern, escape="\\"), col(RunRow.notes).ilike(pattern, escape="\\")))
        columns = [getattr(RunRow, c) for c in _SUMMARY_COLS]
        with self.db.read() as session:
            total = session.exec(select(func.count()).select_from(RunRow).where(*conds)).one()
            stmt = select(*columns).where(*conds).order_by(_SORTS[query.sort], col(RunRow.id)).offset(query.offset).limit(query.limit)
            rows = session.exec(stmt).all()
        return [dict(zip(_SUMMARY_COLS, r, strict=True)) for r in rows], int(total)

    def _list_overlay(self, fetched: _Fetched) -> tuple[Any, ...]:
        """The in-memory progress of the page's runs (the one part of an item not from the database)."""
        progress = self.jobs.progress
        return tuple(progress(r["id"]) for r in fetched.value[0])

    def _list_model(self, query: ListQuery, fetched: _Fetched, overlay: tuple[Any, ...]) -> S.RunList:
        items, total = fetched.value
        items = [r if p is None else {**r, "progress": p[0]} for r, p in zip(items, overlay, strict=True)]
        return S.RunList.model_validate({"items": items, "total": total, "limit": query.limit, "offset": query.offset})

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
        query = ListQuery(kind, status, created_after, created_before, q, limit, offset, sort)
        fetched = self._cached(("list", query), self._fetch_list, self.db.fast, None, query)
        return self._list_model(query, fetched, self._list_overlay(fetched))

    async def list_json(self, query: ListQuery) -> bytes:
        """:meth:`list` for the async route, serialised (see the module docstring)."""
        fetched = await self._read_inline(("list", query), self._fetch_list, query)
        overlay = self._list_overlay(fetched)
        done = fetched.json
        if done is not None and done[0] == overlay:
            return done[1]
        model = self._list_model(query, fetched, overlay)
        body = model.__pydantic_serializer__.to_json(model)
        fetched.json = (overlay, body)
        return body

    # one run ------------------------------------------------------------------------------
    def _fetch_run(
        self, fast: FastReader | None, deadline_s: float | None, run_id: str
    ) -> tuple[dict[str, Any] | None, builtins.list[S.ModelSummary]]:
        if fast is None:
            return self._fetch_run_orm(run_id)
        cols = _SUMMARY_COLS + _DETAIL_COLS
        rows, model_rows = fast.queries(
            [
                (f"SELECT {', '.join(cols)} FROM runs WHERE id = ?", [run_id]),
                ("SELECT id, run_id, name, created_at, json_extract(data, '$.method'),"
                 " coalesce(json_extract(data, '$.operating_point.throttle_deg'), json_extract(data, '$.model.u_offset')),"
                 " json_extract(data, '$.operating_point.speed_rpm') FROM models WHERE run_id = ? ORDER BY id", [run_id]),
            ],
            deadline_s=deadline_s,
        )
        if not rows:
            return None, []
        parse = fast.parse_datetime
        fields: dict[str, Any] = {}
        for c, v in zip(cols, rows[0], strict=True):
            if c in _DATETIME_COLS:
                v = parse(v)
            elif c in _JSON_COLS:
                v = json.loads(v) if v is not None else None
            fields[c] = v
        models = [S.ModelSummary(id=m[0], run_id=m[1], name=m[2], created_at=parse(m[3]), method=m[4],
                                 throttle_deg=m[5], speed_rpm=m[6]) for m in model_rows]
        return fields, models

    def _fetch_run_orm(self, run_id: str) -> tuple[dict[str, Any] | None, builtins.list[S.ModelSummary]]:
        with self.db.read() as session:
            row = session.get(RunRow, run_id)
            if row is None:
                return None, []
            models = session.exec(select(ModelRow).where(ModelRow.run_id == run_id).order_by(col(ModelRow.id))).all()
        return {c: getattr(row, c) for c in _SUMMARY_COLS + _DETAIL_COLS}, [_model_summary(m) for m in models]

    def _run_model(self, run_id: str, fetched: _Fetched) -> S.RunPublic:
        fields, models = fetched.value
        if fields is None:
            raise NotFound(f"no run with id {run_id!r}", field="id")
        progress = self.jobs.progress(run_id)
        base = _summary(fields, progress).model_dump()
        live = None
        live_run = self.live.get(run_id)
        events = fields["events"]
        if live_run is not None:
            live = S.LiveInfo(lease_held=self.live.lease_held(run_id), demand=self.live.demand(run_id))
            with live_run.lock:
                events = [dict(e) for e in live_run.session.events]
        has_signals = fields["signals_file"] is not None or fields["status"] in ACTIVE_STATUSES
        return S.RunPublic(
            **base,
            notes=fields["notes"],
            config=fields["config"],
            code_version=fields["code_version"],
            progress_message=progress[1] if progress else fields["progress_message"],
            summary=fields["summary"],
            events=events,
            models=models,
            channels=self._channel_infos(fields) if has_signals else [],
            live=live,
        )

    def _channel_infos(self, fields: dict[str, Any]) -> builtins.list[S.ChannelInfo]:
        """The run's own stored channels with units; the bench's while it is still running."""
        if not fields["signals_file"]:
            return _CHANNEL_INFOS if fields["kind"] in ("bench", "live") else []
        try:
            names = self.store.names(fields["signals_file"])
        except FileNotFoundError:
            return []
        return [S.ChannelInfo(name=n, unit=u) for n, u in channel_units([n for n in names if n != "time_s"]).items()]

    def get(self, run_id: str) -> S.RunPublic:
        """One run in full."""
        return self._run_model(run_id, self._cached(("run", run_id), self._fetch_run, self.db.fast, None, run_id))

    async def get_json(self, run_id: str) -> bytes:
        """:meth:`get` for the async route, serialised (see the module docstring)."""
        fetched = await self._read_inline(("run", run_id), self._fetch_run, run_id)
        # a live session's state (lease, demand, events) changes without database writes: never reuse it
        reusable = self.live.get(run_id) is None
        overlay = (self.jobs.progress(run_id),)
        done = fetched.json
        if reusable and done is not None and done[0] == overlay:
            return done[1]
        model = self._run_model(run_id, fetched)
        body = model.__pydantic_serializer__.to_json(model)
        if reusable:
            fetched.json = (overlay, body)
        return body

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
            self.live.stop(run_id, None, "cancel")  # any client may end a session this way, as with the e-stop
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
        self.live.stop(run_id, token, "emergency" if emergency else "operator")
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
        if t0 is not None and t1 is not None and t1 < t0:
            raise Unprocessable(f"the window ends (t1 = {t1:g} s) before it starts (t0 = {t0:g} s)", field="t1")
        row = self._row(run_id)
        source, data = self._channels_of(row)
        wanted = _parse_channels(channels, data)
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
            yield (",".join(f"{n} [{u}]" for n, u in channel_units(names).items()) + "\n").encode()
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
        units = channel_units(names)
        fields = [pa.field(n, pa.from_numpy_dtype(data[n].dtype), metadata={"unit": units[n]}) for n in names]
        meta = {
            "enginebench.run_id": row.id,
            "enginebench.kind": row.kind,
            "enginebench.status": row.status,
            "enginebench.config": json.dumps(row.config),
            "enginebench.seed": str(row.seed),
            "enginebench.code_version": row.code_version,
            "enginebench.engine_core_version": __version__,
            "enginebench.units": json.dumps(units),
        }
        table = pa.Table.from_arrays([pa.array(data[n]) for n in names], schema=pa.schema(fields, metadata=meta))
        sink = io.BytesIO()
        pq.write_table(table, sink, compression="zstd")
        return f"enginebench-{row.kind}-{run_id}.parquet", sink.getvalue()

    # --- models -------------------------------------------------------------------------
    def list_models(self, *, run_id: str | None, method: str | None, limit: int, offset: int) -> S.ModelList:
        conds: list[Any] = [ModelRow.run_id == run_id] if run_id else []
        if method:
            conds.append(func.json_extract(col(ModelRow.data), "$.method") == method)
        with self.db.read() as session:
            total = session.exec(select(func.count()).select_from(ModelRow).where(*conds)).one()
            stmt = select(ModelRow).where(*conds).order_by(col(ModelRow.created_at).desc(), col(ModelRow.id))
            rows = session.exec(stmt.offset(offset).limit(limit)).all()
        return S.ModelList(items=[_model_summary(m) for m in rows], total=int(total), limit=limit, offset=offset)

    def get_model(self, model_id: str) -> S.ModelPublic:
        with self.db.read() as session:
            m = session.get(ModelRow, model_id)
        if m is None:
            raise NotFound(f"no model with id {model_id!r}", field="id")
        return S.ModelPublic(**_model_fields(m), data=m.data)


def _like_pattern(q: str) -> str:
    return "%" + q.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_") + "%"


def _parse_channels(channels: str | None, data: dict[str, np.ndarray]) -> list[str]:
    """Requested channel names, checked against the run's own channels (or the bench's)."""
    available = [n for n in data if n != "time_s"] if data else [n for n, _ in CHANNELS]
    if not channels:
        return available
    names = [c.strip() for c in channels.split(",") if c.strip()]
    known = set(available) if data else set(CHANNEL_UNITS)
    unknown = [n for n in names if n not in known and n != "time_s"]
    if unknown:
        raise Unprocessable(f"unknown channel(s) {', '.join(unknown)}; this run has: {', '.join(available)}", field="channels")
    if "time_s" in names:
        names.remove("time_s")
    return names


def _tolist(v: np.ndarray) -> list[float | None]:
    if np.all(np.isfinite(v)):
        return list(v.tolist())
    return [float(x) if np.isfinite(x) else None for x in v]
