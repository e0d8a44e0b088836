"""Keyset cursors of the run list: an opaque token saying where the next page starts.

Every sort of the list ends its pages with a cursor holding the sort, the last item's sort value
and its id; the next page is the rows after that pair in the sort's order, read straight from
the list's index however deep the page (``OFFSET`` reads and drops every row before it).  The
tie-break ``id`` runs in the sort's direction, so ``(column, id)`` compares as one row value.

A nullable column (``wall_duration_s``: NULL until a run has finished) places its NULLs as SQLite
does on both back ends: first ascending, last descending.  A row comparison never selects a NULL,
so the rows after a cursor are then up to two *segments*, each one range of the column's index
read in the index's own order: the NULL rows (ordered by id alone) and the non-NULL rows (by
``(column, id)``).  Within one segment where NULLs go does not matter, so each segment is ordered
as the plain index (``ASC`` / ``DESC`` with the database's default NULL placement) and PostgreSQL
reads it from ``ix_runs_list_wall_duration`` forwards or backwards; the caller takes the segments
in the order :func:`segments` gives them, which is the sort's order.

A cursor also carries a fingerprint of its list's filters (:func:`list_scope`): it pages only the
list it came from, and given with other filters it is a 422 rather than a page of another list.
"""

from __future__ import annotations

import base64
import hashlib
import json
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import ColumnElement, and_, or_, tuple_, union_all
from sqlmodel import select
from sqlmodel.sql.expression import Select

from server.db import RunRow
from server.errors import Unprocessable


@dataclass(frozen=True)
class ListSort:
    """One sort of the run list: its column, direction, and whether the column can be NULL."""

    column: str
    descending: bool
    nullable: bool = False

    @property
    def direction(self) -> str:
        """``DESC`` or ``ASC`` (SQL)."""
        return "DESC" if self.descending else "ASC"


#: Sort key of ``GET /api/runs`` -> its column and direction; every sort pages by cursor.
KEYSET_SORTS: dict[str, ListSort] = {
    "created_at": ListSort("created_at", descending=False),
    "-created_at": ListSort("created_at", descending=True),
    "duration": ListSort("sim_duration_s", descending=False),
    "-duration": ListSort("sim_duration_s", descending=True),
    "wall_duration": ListSort("wall_duration_s", descending=False, nullable=True),
    "-wall_duration": ListSort("wall_duration_s", descending=True, nullable=True),
}


@dataclass(frozen=True)
class Segment:
    """One index range of a list page.

    ``null`` is ``True`` for the column's NULL rows, ``False`` for its non-NULL rows and ``None`` for
    a column that is never NULL (no test).  ``after`` is the cursor's ``(value, id)`` when the range
    starts after it (for the NULL segment only the id bounds it), ``None`` when the range starts at
    its beginning.
    """

    null: bool | None
    after: tuple[Any, str] | None = None


def segments(sort: str, after: tuple[Any, str] | None) -> list[Segment]:
    """The segments holding the rows after ``after`` (``None``: the whole list), in the sort's order."""
    key = KEYSET_SORTS[sort]
    if not key.nullable:
        return [Segment(None, after)]
    nulls_first = not key.descending
    if after is None:
        return [Segment(True), Segment(False)] if nulls_first else [Segment(False), Segment(True)]
    if after[0] is None:  # the cursor is inside the NULL segment
        return [Segment(True, after), Segment(False)] if nulls_first else [Segment(True, after)]
    return [Segment(False, after)] if nulls_first else [Segment(False, after), Segment(True)]


def segment_sql(sort: str, segment: Segment, bind: Callable[[Any], Any] = lambda v: v) -> tuple[list[str], list[Any]]:
    """SQL conditions (``?`` parameters) and their values selecting ``segment``; ``bind`` converts the sort value."""
    key = KEYSET_SORTS[sort]
    op = "<" if key.descending else ">"
    conds: list[str] = []
    params: list[Any] = []
    if segment.null is True:
        conds.append(f"{key.column} IS NULL")
    elif segment.null is False:
        conds.append(f"{key.column} IS NOT NULL")
    if segment.after is not None:
        value, run_id = segment.after
        if segment.null is True:
            conds.append(f"id {op} ?")
            params.append(run_id)
        else:
            conds.append(f"({key.column}, id) {op} (?, ?)")
            params += [bind(value), run_id]
    return conds, params


def segment_clauses(sort: str, segment: Segment, column: Any, id_column: Any) -> list[ColumnElement[bool]]:
    """:func:`segment_sql` as SQLAlchemy clauses on the mapped ``column`` and ``id_column``."""
    key = KEYSET_SORTS[sort]
    clauses: list[ColumnElement[bool]] = []
    if segment.null is True:
        clauses.append(column.is_(None))
    elif segment.null is False:
        clauses.append(column.is_not(None))
    if segment.after is not None:
        value, run_id = segment.after
        if segment.null is True:
            clauses.append(id_column < run_id if key.descending else id_column > run_id)
        else:
            row, bound = tuple_(column, id_column), tuple_(value, run_id)
            clauses.append(row < bound if key.descending else row > bound)
    return [and_(*clauses)] if clauses else []


def page_sql(
    sort: str,
    after: tuple[Any, str] | None,
    where: Sequence[str],
    params: Sequence[Any],
    columns: Sequence[str],
    limit: int,
    offset: int = 0,
    bind: Callable[[Any], Any] = lambda v: v,
) -> tuple[str, list[Any]]:
    """One statement (``?`` parameters) reading ``limit`` rows of ``columns`` after ``after`` and ``offset``.

    ``where`` and ``params`` are the list's filters.  A sort over a nullable column reads each of its
    segments from the index (each at most ``offset + limit`` rows) and orders their union.
    """
    key = KEYSET_SORTS[sort]
    cols = ", ".join(columns)
    parts = []
    for seg in segments(sort, after):
        conds, seg_params = segment_sql(sort, seg, bind)
        sql = f"SELECT {cols} FROM runs WHERE {' AND '.join([*where, *conds]) or 'TRUE'} ORDER BY {key.column} {key.direction}, id {key.direction}"
        parts.append((sql, [*params, *seg_params]))
    if len(parts) == 1:
        return f"{parts[0][0]} LIMIT ? OFFSET ?", [*parts[0][1], limit, offset]
    union = " UNION ALL ".join(f"SELECT * FROM ({sql} LIMIT ?)" for sql, _ in parts)
    nulls = "LAST" if key.descending else "FIRST"
    union_params = [v for _, p in parts for v in (*p, offset + limit)]
    return (
        f"{union} ORDER BY {key.column} {key.direction} NULLS {nulls}, id {key.direction} LIMIT ? OFFSET ?",
        [*union_params, limit, offset],
    )


def _order(source: Any, key: ListSort, *, nulls: bool) -> tuple[Any, Any]:
    """``ORDER BY`` of ``key`` on ``source``'s columns; ``nulls`` places NULLs as the list does (else the default)."""
    column, id_column = source.c[key.column], source.c.id
    if key.descending:
        return (column.desc().nulls_last() if nulls and key.nullable else column.desc()), id_column.desc()
    return (column.asc().nulls_first() if nulls and key.nullable else column.asc()), id_column.asc()


def page_select(
    sort: str,
    after: tuple[Any, str] | None,
    where: Sequence[Any],
    columns: Sequence[str],
    limit: int,
    offset: int = 0,
    *,
    source: Any = None,
) -> Select[*tuple[Any, ...]]:
    """:func:`page_sql` as a SQLAlchemy statement on the ``runs`` table or a ``source`` with its columns (a CTE)."""
    key = KEYSET_SORTS[sort]
    source = RunRow.__table__ if source is None else source  # type: ignore[attr-defined]
    selects: list[Select[*tuple[Any, ...]]] = [
        Select(*(source.c[c] for c in columns))
        .where(*where, *segment_clauses(sort, seg, source.c[key.column], source.c.id))
        .order_by(*_order(source, key, nulls=False))
        for seg in segments(sort, after)
    ]
    if len(selects) == 1:
        return selects[0].offset(offset).limit(limit)
    subs = [s.limit(offset + limit).subquery() for s in selects]
    u = union_all(*(select(*sub.c) for sub in subs)).subquery()
    return Select(*(u.c[c] for c in columns)).order_by(*_order(u, key, nulls=True)).offset(offset).limit(limit)


def _matches(source: Any, pattern: str) -> ColumnElement[bool]:
    return or_(source.c.label.ilike(pattern, escape="\\"), source.c.notes.ilike(pattern, escape="\\"))


def search_select(
    sort: str,
    after: tuple[Any, str] | None,
    where: Sequence[Any],
    pattern: str,
    columns: Sequence[str],
    limit: int,
    offset: int = 0,
) -> Select[*tuple[Any, ...]]:
    """A page of a text search (``label`` or ``notes`` ILIKE ``pattern``) whose matches are few, from the trigram indexes.

    Reading the list's index in order and filtering stops early when matches are dense among the
    first rows and reads most of the history when they are rare there; PostgreSQL's planner assumes
    matches spread evenly over the order and can take that plan for matches that are all old
    (16 000 rows read of 20 000 for 1 026 matches, 60 000 of 100 000 at 100 k runs).  This
    statement collects the matches through the trigram indexes in a ``MATERIALIZED`` CTE of ids and
    sort values (no ordered index scan can be chosen for it), sorts only them and reads the page's
    rows by id.  The caller uses it when the list's capped count says the matches are at most the
    cap, and for more matches when :func:`probe_select` found no full page near the cursor; its work
    is bounded by the number of matches.
    """
    key = KEYSET_SORTS[sort]
    table = RunRow.__table__  # type: ignore[attr-defined]
    found = Select(table.c.id, table.c[key.column]).where(*where, _matches(table, pattern)).cte("matches")
    page = page_select(sort, after, [], ("id", key.column), limit, offset, source=found.prefix_with("MATERIALIZED")).subquery()
    return Select(*(table.c[c] for c in columns)).join(page, page.c.id == table.c.id).order_by(*_order(page, key, nulls=True))


#: Rows of the list's order a text search with many matches reads before it gives up on finding its page
#: there: on PostgreSQL with 100 k runs, 4000 rows filter in about 7 ms.
PROBE_ROWS = 4000


def probe_select(
    sort: str,
    after: tuple[Any, str] | None,
    where: Sequence[Any],
    pattern: str,
    columns: Sequence[str],
    limit: int,
    offset: int = 0,
) -> Select[*tuple[Any, ...]]:
    """A page of a text search from the first :data:`PROBE_ROWS` rows of the list's order only.

    For a search with many matches (more than the count's cap) whose matches are dense near the
    page, this is the page, read in a few milliseconds.  The planner's own plan (an ordered index
    scan that filters) has no bound: for 11 111 matches that were all older than the newest
    60 000 runs it read those 60 000 (111 ms at 100 k runs).  When the probe holds fewer than
    ``limit`` rows the caller falls back to :func:`search_select`, whose work is bounded by the
    number of matches (22 ms for those 11 111).  Only for a sort that is never NULL: a nullable
    sort's window is two segments, and the NULL one (few rows) is read through the whole index.
    """
    key = KEYSET_SORTS[sort]
    read = list(dict.fromkeys([*columns, "label", "notes", key.column, "id"]))
    window = page_select(sort, after, where, read, PROBE_ROWS).subquery()
    return (
        Select(*(window.c[c] for c in columns))
        .where(_matches(window, pattern))
        .order_by(*_order(window, key, nulls=True))
        .offset(offset)
        .limit(limit)
    )


def list_scope(**filters: Any) -> str:
    """A short fingerprint of a list's filters (``None`` for an absent one); its cursors carry it."""
    plain = {k: (v.isoformat() if isinstance(v, datetime) else v) for k, v in sorted(filters.items())}
    return hashlib.sha256(json.dumps(plain, separators=(",", ":")).encode()).hexdigest()[:16]


def encode_cursor(sort: str, value: Any, run_id: str, scope: str = "") -> str:
    """The cursor after the item with sort ``value`` (``None`` for a NULL of a nullable sort) and ``run_id``, in list ``scope``."""
    v = value.isoformat() if isinstance(value, datetime) else None if value is None else float(value)
    raw = json.dumps([sort, v, run_id, scope], separators=(",", ":")).encode()
    return base64.urlsafe_b64encode(raw).decode().rstrip("=")


#: What a cursor's id may be: the ids this server makes (run, dataset and model ids).
_CURSOR_ID = re.compile(r"[0-9A-Za-z_-]{1,40}")


def _sort_value(key: ListSort, value: Any) -> Any:
    """The cursor's sort value as the column holds it; ``ValueError`` for anything a cursor of ``key`` never carries."""
    if value is None:
        if not key.nullable:
            raise ValueError("a NULL sort value for a column that is never NULL")
        return None
    if key.column == "created_at":
        if not isinstance(value, str):
            raise ValueError("a created_at cursor holds an ISO 8601 time")
        when = datetime.fromisoformat(value)
        try:
            return when.replace(tzinfo=UTC) if when.tzinfo is None else when.astimezone(UTC)
        except OverflowError:
            raise ValueError("a created_at cursor's time is outside the calendar in UTC") from None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError("a duration cursor holds a finite number")
    return float(value)


def decode_cursor(token: str, sort: str, scope: str = "") -> tuple[Any, str]:
    """``(value, id)`` of a cursor made for ``sort`` in list ``scope`` (:func:`list_scope`); a 422 naming ``cursor`` for anything else.

    Only what :func:`encode_cursor` writes is taken: a tampered token (an id with characters no id
    has, a malformed time or one outside the calendar in UTC, a NaN, infinite or non-numeric
    duration) is refused here rather than reaching the database; a time without a zone is UTC.
    """
    if sort not in KEYSET_SORTS:
        raise Unprocessable(f"a cursor pages only the sorts {', '.join(KEYSET_SORTS)}; not sort={sort}", field="cursor")
    key = KEYSET_SORTS[sort]
    bad = Unprocessable("not a cursor of this list; pass next_cursor of the previous page unchanged", field="cursor")
    try:
        fields = json.loads(base64.urlsafe_b64decode(token + "=" * (-len(token) % 4)), parse_constant=_no_constant)
        made_for, value, run_id, made_in = fields
    except (ValueError, TypeError) as exc:
        raise bad from exc
    if made_for != sort:
        if isinstance(made_for, str) and made_for in KEYSET_SORTS:
            raise Unprocessable(f"this cursor was made for sort={made_for}, not sort={sort}", field="cursor")
        raise bad
    if made_in != scope:
        raise Unprocessable(
            "this cursor pages a list with other filters; give the filters of the page it came from, or no cursor",
            field="cursor",
        )
    if not isinstance(run_id, str) or _CURSOR_ID.fullmatch(run_id) is None:
        raise bad
    try:
        return _sort_value(key, value), run_id
    except ValueError as exc:
        raise bad from exc


def _no_constant(name: str) -> None:
    """``json.loads`` hook: ``NaN`` and ``Infinity`` are not JSON, and no cursor holds them."""
    raise ValueError(f"{name} in a cursor")
