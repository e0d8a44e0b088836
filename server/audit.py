"""The audit trail: an append-only table of every state change, written with the change itself.

A state-changing endpoint declares its action (``require("engineer", audit="run.delete")``,
see :mod:`server.permissions`); the dependency opens a :class:`PendingAudit` for the request
(who, from where, what, on which target; a create names the new id with :func:`created`).  :func:`attach_pending` is the database's
``before_commit`` hook: the request's first write adds the entry to its own session, so the
change and its entry commit in one transaction, or neither does.  A change that is not a
database write (a live command, a lease, an e-stop, a job cancelled in memory) has its entry
written on its own right after the change succeeded.  A failed request writes none.

Nothing in the server updates or deletes an audit row (append-only by construction; the
table has no API to change it), and SQLite triggers refuse ``UPDATE`` and ``DELETE`` on it.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterator
from contextvars import ContextVar
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

from sqlalchemy import JSON, Column, event, text
from sqlmodel import Field, Session, SQLModel, col, select

from engine_core import spreadsheet_safe
from server.db import Database, utcnow
from server.principal import Principal


class AuditRow(SQLModel, table=True):
    """One recorded state change."""

    __tablename__ = "audit_log"

    id: int | None = Field(default=None, primary_key=True)
    at: datetime = Field(default_factory=utcnow, index=True)
    actor: str = Field(index=True, max_length=64)
    role: str = Field(max_length=16)
    via: str = Field(max_length=16)
    source: str = Field(default="", max_length=100)
    action: str = Field(index=True, max_length=64)
    target: str = Field(default="", index=True, max_length=200)
    detail: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))


@event.listens_for(AuditRow.__table__, "after_create")  # type: ignore[attr-defined]
def _append_only(target: Any, connection: Any, **_: Any) -> None:
    if connection.dialect.name == "sqlite":
        for op in ("UPDATE", "DELETE"):
            connection.execute(
                text(
                    f"CREATE TRIGGER IF NOT EXISTS audit_log_no_{op.lower()} BEFORE {op} ON audit_log "
                    "BEGIN SELECT RAISE(ABORT, 'the audit log is append-only'); END"
                )
            )


@dataclass
class PendingAudit:
    """The entry a request will write once its change is stored."""

    actor: Principal
    source: str
    action: str
    target: str
    detail: dict[str, Any] = field(default_factory=dict)
    written: bool = False
    #: the request changed nothing worth a record (a lease renewed by its holder's heartbeat)
    unchanged: bool = False

    def row(self) -> AuditRow:
        return AuditRow(
            actor=self.actor.username,
            role=self.actor.role,
            via=self.actor.via,
            source=self.source,
            action=self.action,
            target=self.target,
            detail=self.detail,
        )


_pending: ContextVar[PendingAudit | None] = ContextVar("enginebench_pending_audit", default=None)


def begin(entry: PendingAudit) -> None:
    """Open the request's pending entry (the permission dependency calls this)."""
    _pending.set(entry)


def pending() -> PendingAudit | None:
    """The request's pending entry, if it declared an action; services may add to its ``detail``."""
    return _pending.get()


def note(**detail: Any) -> None:
    """Add what the request changed to its pending entry's ``detail`` (a command's values, a limit's levels)."""
    entry = _pending.get()
    if entry is not None and not entry.written:
        entry.detail.update(detail)


def unchanged() -> None:
    """Mark the request's entry as not to be written: it changed nothing (the lease holder renewing it)."""
    entry = _pending.get()
    if entry is not None:
        entry.unchanged = True


def created(new_id: str) -> None:
    """Name what the request created, before the write that stores it: the entry's target when the
    path named none (``run.create``), else ``detail["created"]`` (``run.rerun`` targets the source run)."""
    entry = _pending.get()
    if entry is None or entry.written:
        return
    if entry.target:
        entry.detail["created"] = new_id
    else:
        entry.target = new_id


def _mark_dml(conn: Any, _cursor: Any, statement: str, *_: Any) -> None:
    if statement.lstrip()[:6].upper() in ("INSERT", "UPDATE", "DELETE"):
        conn.info["enginebench_dml"] = True


def _clear_dml(conn: Any) -> None:
    conn.info.pop("enginebench_dml", None)


def attach_pending(session: Session) -> None:
    """``Database.before_commit``: add the request's entry to the transaction of its first write that changes
    something (a write that only read, e.g. to find the run missing, carries no entry)."""
    wrote = bool(session.new or session.dirty or session.deleted)
    if session.in_transaction():
        wrote = bool(session.connection().info.pop("enginebench_dml", False)) or wrote
    entry = _pending.get()
    if entry is not None and not entry.written and wrote:
        session.add(entry.row())
        entry.written = True


def install(db: Database) -> None:
    """Make ``db``'s writes carry the request's audit entry (see the module docstring)."""
    event.listen(db.engine, "before_cursor_execute", _mark_dml)
    # the mark is the present transaction's: a pooled connection whose write was committed by a
    # path without the hook (the run admission, a background writer) hands on no stale mark
    for ends in ("begin", "commit", "rollback"):
        event.listen(db.engine, ends, _clear_dml)
    db.before_commit = attach_pending


def finish(db: Database, entry: PendingAudit) -> None:
    """After a successful request: write the entry on its own if no database write carried it (and it changed something)."""
    if not entry.written and not entry.unchanged:
        entry.written = True
        db.write(lambda s: s.add(entry.row()))


def record(db: Database, actor: Principal, source: str, action: str, target: str = "", **detail: Any) -> None:
    """Write one entry now (a login: an event with no other write)."""
    record_named(db, actor.username, actor.role, actor.via, source, action, target, **detail)


def record_named(
    db: Database, actor: str, actor_role: str, via: str, source: str, action: str, target: str = "", **detail: Any
) -> None:
    """:func:`record` for a caller who is not a principal (a failed login names the user name tried)."""
    row = AuditRow(actor=actor, role=actor_role, via=via, source=source, action=action, target=target, detail=detail)
    token = _pending.set(None)  # this entry is not the request's declared one
    try:
        db.write(lambda s: s.add(row))
    finally:
        _pending.reset(token)


@dataclass(frozen=True)
class AuditQuery:
    actor: str | None = None
    action: str | None = None
    target: str | None = None
    after: datetime | None = None
    before: datetime | None = None
    limit: int = 100
    offset: int = 0


def _conds(q: AuditQuery) -> list[Any]:
    conds: list[Any] = []
    if q.actor:
        conds.append(AuditRow.actor == q.actor)
    if q.action:
        conds.append(col(AuditRow.action).startswith(q.action, autoescape=True))  # '%', '_' literal
    if q.target:
        conds.append(AuditRow.target == q.target)
    if q.after:
        conds.append(col(AuditRow.at) >= q.after)
    if q.before:
        conds.append(col(AuditRow.at) <= q.before)
    return conds


def query(db: Database, q: AuditQuery) -> tuple[list[AuditRow], int]:
    """A page of entries, newest first, and the total that match."""
    from sqlalchemy import func

    conds = _conds(q)
    with db.read() as s:
        total = s.exec(select(func.count()).select_from(AuditRow).where(*conds)).one()
        rows = s.exec(select(AuditRow).where(*conds).order_by(col(AuditRow.id).desc()).offset(q.offset).limit(q.limit)).all()
    return list(rows), int(total)


CSV_COLUMNS = ("id", "at", "actor", "role", "via", "source", "action", "target", "detail")


def csv_lines(db: Database, q: AuditQuery, page: int = 1000) -> Iterator[bytes]:
    """Every matching entry as CSV, oldest first, read and sent a page at a time."""
    import json

    yield (",".join(CSV_COLUMNS) + "\n").encode()
    conds = _conds(q)
    last = 0
    while True:
        with db.read() as s:
            rows = s.exec(select(AuditRow).where(*conds, col(AuditRow.id) > last).order_by(col(AuditRow.id)).limit(page)).all()
        if not rows:
            return
        buf = io.StringIO()
        w = csv.writer(buf)
        for r in rows:
            w.writerow(
                [
                    r.id,
                    r.at.isoformat(),
                    *(spreadsheet_safe(v) for v in (r.actor, r.role, r.via, r.source, r.action, r.target)),
                    json.dumps(r.detail, sort_keys=True),
                ]
            )
        last = rows[-1].id or last
        yield buf.getvalue().encode()
