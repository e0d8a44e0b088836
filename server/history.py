"""Run history: the shared run list (filtered, sorted, paged by offset or keyset cursor), one run in full,
annotation and soft deletion.

The two hottest reads, the run list and one run, select only the columns their response
needs (the list never touches the config/summary/events JSON) through the database's
:class:`~server.db.FastReader` when there is one, keep what they fetched in a small cache
that any committed write invalidates, and have ``*_json`` variants for the async routes:
those run the query on the event loop (sub-millisecond) and move to a worker thread only if
it overruns a deadline, and return the response already serialised by pydantic.
"""

from __future__ import annotations

import builtins
import json
import threading
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import func, or_
from sqlmodel import col, select
from starlette.concurrency import run_in_threadpool

from engine_core import CHANNELS, RUN_KINDS
from server import audit
from server import schemas as S
from server.cursor import (
    KEYSET_SORTS,
    decode_cursor,
    encode_cursor,
    list_scope,
    page_select,
    page_sql,
    probe_select,
    search_select,
)
from server.db import ACTIVE_STATUSES, FastReader, ModelRow, ReadTooSlow, RunRow, utcnow
from server.errors import Conflict, NotFound, Unprocessable
from server.model_store import model_summary
from server.principal import current_principal
from server.query_params import utc_time
from server.run_context import RunContext, refuse_nul
from server.schemas import LIST_COUNT_CAP
from server.storage import SignalsUnreadable, channel_units

#: Columns of a list item (:class:`~server.schemas.RunSummary`), in this order.
_SUMMARY_COLS = (
    "id",
    "kind",
    "status",
    "label",
    "seed",
    "created_at",
    "started_at",
    "finished_at",
    "wall_duration_s",
    "sim_duration_s",
    "progress",
    "reason",
    "n_samples",
    "rerun_of",
    "created_by",
    "sweep_id",
)
_DATETIME_COLS = frozenset({"created_at", "started_at", "finished_at"})
#: Further columns of one run in full (:class:`~server.schemas.RunPublic`); the last three are JSON.
_DETAIL_COLS = ("notes", "code_version", "progress_message", "signals_file", "config", "summary", "events")
_JSON_COLS = frozenset({"config", "summary", "events"})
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
class _ListPage:
    """One list read: the page's rows (one more than the limit when there are more) and the capped count."""

    items: list[dict[str, Any]]
    total: int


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
    cursor: str | None = None

    def __post_init__(self) -> None:
        if self.cursor is not None and self.offset:
            raise Unprocessable("give either offset or cursor, not both", field="cursor")
        if self.kind is not None and self.kind not in RUN_KINDS:
            raise Unprocessable(f"unknown run kind {self.kind!r}; allowed: {', '.join(RUN_KINDS)}", field="kind")
        # a time without a zone (``2026-12-13T20:31`` or a bare date) is taken as UTC, the zone runs are stored in
        for name in ("created_after", "created_before"):
            object.__setattr__(self, name, utc_time(getattr(self, name), name))
        refuse_nul(self.q, "q")

    @property
    def scope(self) -> str:
        """The fingerprint of the filters (:func:`~server.cursor.list_scope`) this list's cursors carry."""
        return list_scope(
            kind=self.kind, status=self.status, created_after=self.created_after, created_before=self.created_before, q=self.q
        )


def _summary(fields: dict[str, Any], progress: tuple[float, str] | None = None) -> S.RunSummary:
    values = {c: fields[c] for c in _SUMMARY_COLS}
    if progress:
        values["progress"] = progress[0]
    return S.RunSummary(**values)


class RunHistory:
    """Reads of the run history (cached, see the module docstring), annotation and deletion."""

    def __init__(self, ctx: RunContext) -> None:
        self.ctx = ctx
        self._cache: dict[tuple[Any, ...], _Fetched] = {}
        self._cache_gen = -1
        self._cache_lock = threading.Lock()

    def _cached(self, key: tuple[Any, ...], fetch: Any, *args: Any) -> _Fetched:
        """``fetch(*args)``, remembered until the next committed write."""
        if self.ctx.db.shared:  # other replicas write too: their commits do not move our generation
            return _Fetched(fetch(*args))
        gen = self.ctx.db.generation  # read before fetching: what is fetched is at least this new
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
        fast = self.ctx.db.fast
        if fast is not None:
            try:
                return self._cached(key, fetch, fast, INLINE_READ_DEADLINE_S, *args)
            except ReadTooSlow:
                pass
        return await run_in_threadpool(self._cached, key, fetch, fast, None, *args)

    # list ---------------------------------------------------------------------------------
    def _fetch_list(self, fast: FastReader | None, deadline_s: float | None, query: ListQuery) -> _ListPage:
        if fast is None:
            return self._fetch_list_orm(query)
        conds: list[str] = ["deleted_at IS NULL"]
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
        where = " WHERE " + " AND ".join(conds)
        after = decode_cursor(query.cursor, query.sort, query.scope) if query.cursor is not None else None
        bind = fast.bind_datetime if KEYSET_SORTS[query.sort].column == "created_at" else (lambda v: v)
        page = page_sql(query.sort, after, conds, params, _SUMMARY_COLS, query.limit + 1, query.offset, bind)
        total_rows, rows = fast.queries(
            [(f"SELECT count(*) FROM (SELECT 1 FROM runs{where} LIMIT ?)", [*params, LIST_COUNT_CAP + 1]), page],
            deadline_s=deadline_s,
        )
        parse = fast.parse_datetime
        items = [{c: (parse(v) if c in _DATETIME_COLS else v) for c, v in zip(_SUMMARY_COLS, r, strict=True)} for r in rows]
        return _ListPage(items, int(total_rows[0][0]))

    def _fetch_list_orm(self, query: ListQuery) -> _ListPage:
        conds: list[Any] = [col(RunRow.deleted_at).is_(None)]
        if query.kind:
            conds.append(RunRow.kind == query.kind)
        if query.status:
            conds.append(RunRow.status == query.status)
        if query.created_after:
            conds.append(col(RunRow.created_at) >= query.created_after)
        if query.created_before:
            conds.append(col(RunRow.created_at) <= query.created_before)
        search: list[Any] = []
        if query.q:
            pattern = _like_pattern(query.q)
            search.append(or_(col(RunRow.label).ilike(pattern, escape="\\"), col(RunRow.notes).ilike(pattern, escape="\\")))
        after = decode_cursor(query.cursor, query.sort, query.scope) if query.cursor is not None else None
        with self.ctx.db.read() as session:
            matching = select(RunRow.id).where(*conds, *search).limit(LIST_COUNT_CAP + 1).subquery()
            total = session.exec(select(func.count()).select_from(matching)).one()
            if not query.q:
                rows = session.exec(page_select(query.sort, after, conds, _SUMMARY_COLS, query.limit + 1, query.offset)).all()
            elif total <= LIST_COUNT_CAP:  # few matches: read through the trigram indexes, sorted alone
                few = search_select(query.sort, after, conds, pattern, _SUMMARY_COLS, query.limit + 1, query.offset)
                rows = session.exec(few).all()
            elif KEYSET_SORTS[query.sort].nullable:  # many matches, a sort read in two segments: the planner's plan
                page = page_select(query.sort, after, [*conds, *search], _SUMMARY_COLS, query.limit + 1, query.offset)
                rows = session.exec(page).all()
            else:  # many matches: dense near the page (the probe finds it), else through the trigram indexes
                probe = probe_select(query.sort, after, conds, pattern, _SUMMARY_COLS, query.limit + 1, query.offset)
                rows = session.exec(probe).all()
                if len(rows) < query.limit + 1:
                    few = search_select(query.sort, after, conds, pattern, _SUMMARY_COLS, query.limit + 1, query.offset)
                    rows = session.exec(few).all()
        return _ListPage([dict(zip(_SUMMARY_COLS, r, strict=True)) for r in rows], int(total))

    def _list_overlay(self, fetched: _Fetched) -> tuple[Any, ...]:
        """The in-memory progress of the page's runs (the one part of an item not from the database)."""
        progress = self.ctx.jobs.progress
        return tuple(progress(r["id"]) for r in fetched.value.items)

    def _list_model(self, query: ListQuery, fetched: _Fetched, overlay: tuple[Any, ...]) -> S.RunList:
        page: _ListPage = fetched.value
        rows, has_more = page.items[: query.limit], len(page.items) > query.limit
        items = [r if p is None else {**r, "progress": p[0]} for r, p in zip(rows, overlay, strict=False)]
        next_cursor = None
        if has_more:
            last = rows[-1]
            next_cursor = encode_cursor(query.sort, last[KEYSET_SORTS[query.sort].column], last["id"], query.scope)
        return S.RunList.model_validate(
            {
                "items": items,
                "total": min(page.total, LIST_COUNT_CAP),
                "total_capped": page.total > LIST_COUNT_CAP,
                "has_more": has_more,
                "next_cursor": next_cursor,
                "limit": query.limit,
                "offset": query.offset,
            }
        )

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
        cursor: str | None = None,
    ) -> S.RunList:
        """Shared history, filtered, sorted and paginated (by offset, or after a keyset ``cursor``)."""
        query = ListQuery(kind, status, created_after, created_before, q, limit, offset, sort, cursor)
        fetched = self._cached(("list", query), self._fetch_list, self.ctx.db.fast, None, query)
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
                (f"SELECT {', '.join(cols)} FROM runs WHERE id = ? AND deleted_at IS NULL", [run_id]),
                (
                    "SELECT id, run_id, name, created_at, json_extract(data, '$.method'),"
                    " coalesce(json_extract(data, '$.operating_point.throttle_deg'), json_extract(data, '$.model.u_offset')),"
                    " json_extract(data, '$.operating_point.speed_rpm'),"
                    " coalesce(json_extract(data, '$.fit_percent_validation'), json_extract(data, '$.model.report.fit_percent_validation')),"
                    " json_extract(data, '$.model.report.order'), coalesce(json_extract(data, '$.source.kind'), 'run')"
                    " FROM models WHERE run_id = ? ORDER BY id",
                    [run_id],
                ),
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
        models = [
            S.ModelSummary(
                id=m[0],
                run_id=m[1],
                name=m[2],
                created_at=parse(m[3]),
                method=m[4],
                throttle_deg=m[5],
                speed_rpm=m[6],
                fit_percent=m[7],
                order=m[8],
                source=m[9],
            )
            for m in model_rows
        ]
        return fields, models

    def _fetch_run_orm(self, run_id: str) -> tuple[dict[str, Any] | None, builtins.list[S.ModelSummary]]:
        with self.ctx.db.read() as session:
            row = session.get(RunRow, run_id)
            if row is None or row.deleted_at is not None:
                return None, []
            models = session.exec(select(ModelRow).where(ModelRow.run_id == run_id).order_by(col(ModelRow.id))).all()
        return {c: getattr(row, c) for c in _SUMMARY_COLS + _DETAIL_COLS}, [model_summary(m) for m in models]

    def _run_model(self, run_id: str, fetched: _Fetched) -> S.RunPublic:
        fields, models = fetched.value
        if fields is None:
            raise NotFound(f"no run with id {run_id!r}", field="id")
        progress = self.ctx.jobs.progress(run_id)
        base = _summary(fields, progress).model_dump()
        live = None
        live_run = self.ctx.live.get(run_id)
        events = fields["events"]
        if live_run is not None:
            with live_run.lock:
                events = [dict(e) for e in live_run.session.events]
                state = live_run.session.state
            live = S.LiveInfo(
                lease_held=self.ctx.live.lease_held(run_id),
                demand=self.ctx.live.demand(run_id),
                state=state,
                lease_holder=self.ctx.live.lease_holder(run_id),
            )
        has_signals = fields["signals_file"] is not None or fields["status"] in ACTIVE_STATUSES
        return S.RunPublic(
            **base,
            notes=fields["notes"],
            # the dataset's file is the server's own path, filled in from dataset_id at every create
            config={k: v for k, v in fields["config"].items() if k != "dataset_file"},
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
            names = self.ctx.store.names(fields["signals_file"])
        except (FileNotFoundError, SignalsUnreadable):
            return []  # the detail page still loads; signals and exports say what is wrong
        return [S.ChannelInfo(name=n, unit=u) for n, u in channel_units([n for n in names if n != "time_s"]).items()]

    def get(self, run_id: str) -> S.RunPublic:
        """One run in full."""
        return self._run_model(run_id, self._cached(("run", run_id), self._fetch_run, self.ctx.db.fast, None, run_id))

    async def get_json(self, run_id: str) -> bytes:
        """:meth:`get` for the async route, serialised (see the module docstring)."""
        fetched = await self._read_inline(("run", run_id), self._fetch_run, run_id)
        # a live session's state (lease, demand, events) changes without database writes: never reuse it
        reusable = self.ctx.live.get(run_id) is None
        overlay = (self.ctx.jobs.progress(run_id),)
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
        refuse_nul(update.label, "label")
        refuse_nul(update.notes, "notes")

        fields = {name: value for name, value in (("label", update.label), ("notes", update.notes)) if value is not None}
        audit.note(**fields)
        if not self.ctx.db.update_run(run_id, **fields):
            raise NotFound(f"no run with id {run_id!r}", field="id")
        return self.get(run_id)

    def delete(self, run_id: str) -> None:
        """Soft-delete a finished run: hidden at once, purged with its models and signals after the retention
        period (:mod:`server.retention`); an admin can restore it until then."""
        row = self.ctx.row(run_id)
        if row.status in ACTIVE_STATUSES:
            raise Conflict(f"run {run_id} is {row.status}; cancel it first", field="status")

        self.ctx.db.update_run(run_id, deleted_at=utcnow(), deleted_by=current_principal().username)


def _like_pattern(q: str) -> str:
    return "%" + q.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_") + "%"
