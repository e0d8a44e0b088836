"""Run history in SQL (sqlmodel): tables, engine set-up and the one writer path.

SQLite runs in WAL mode so readers never block the writer; every write goes through
:meth:`Database.write`, which serialises writers with one lock (SQLite allows a single
writer; a second writer would only meet ``database is locked``).  Readers open their own
short sessions with :meth:`Database.read`.  The URL is a setting, so PostgreSQL needs no
code change here beyond the SQLite pragmas, which are applied only to SQLite.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from typing import Any, TypeVar

from sqlalchemy import JSON, Column, event
from sqlalchemy.engine import Engine
from sqlmodel import Field, Session, SQLModel, create_engine, select

T = TypeVar("T")

#: Statuses a run can have; the last five are terminal.
RUN_STATUSES = ("queued", "running", "succeeded", "failed", "cancelled", "tripped", "interrupted")
ACTIVE_STATUSES = ("queued", "running")


def utcnow() -> datetime:
    """Timezone-aware now (UTC)."""
    return datetime.now(UTC)


class RunRow(SQLModel, table=True):
    """One run of any kind: its config, state, timings and results."""

    __tablename__ = "runs"

    id: str = Field(primary_key=True, max_length=32)
    kind: str = Field(index=True, max_length=32)
    status: str = Field(index=True, max_length=16)
    label: str = Field(default="", index=True, max_length=200)
    notes: str = Field(default="")
    config: dict[str, Any] = Field(sa_column=Column(JSON, nullable=False))
    seed: int = 0
    code_version: str = ""
    rerun_of: str | None = Field(default=None, max_length=32)
    created_at: datetime = Field(default_factory=utcnow, index=True)
    started_at: datetime | None = None
    finished_at: datetime | None = None
    wall_duration_s: float | None = None
    progress: float = 0.0
    progress_message: str = ""
    reason: str = ""
    summary: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))
    events: list[dict[str, Any]] = Field(default_factory=list, sa_column=Column(JSON, nullable=False))
    signals_file: str | None = None
    n_samples: int = 0
    sim_duration_s: float = 0.0


class ModelRow(SQLModel, table=True):
    """One identified model produced by a run."""

    __tablename__ = "models"

    id: str = Field(primary_key=True, max_length=32)
    run_id: str = Field(index=True, foreign_key="runs.id", max_length=32)
    name: str = Field(default="", max_length=200)
    created_at: datetime = Field(default_factory=utcnow)
    data: dict[str, Any] = Field(sa_column=Column(JSON, nullable=False))


def _sqlite_pragmas(dbapi_conn: Any, _record: Any) -> None:
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute("PRAGMA synchronous=NORMAL")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute("PRAGMA busy_timeout=5000")
    cur.close()


class Database:
    """Engine plus the single writer lock."""

    def __init__(self, url: str) -> None:
        is_sqlite = url.startswith("sqlite")
        kwargs: dict[str, Any] = {"connect_args": {"check_same_thread": False, "timeout": 10}} if is_sqlite else {}
        self.engine: Engine = create_engine(url, **kwargs)
        if is_sqlite:
            event.listen(self.engine, "connect", _sqlite_pragmas)
        self._write_lock = threading.Lock()
        SQLModel.metadata.create_all(self.engine)

    @contextmanager
    def read(self) -> Iterator[Session]:
        """A short read-only session of the caller's own."""
        with Session(self.engine, expire_on_commit=False) as session:
            yield session

    def write(self, fn: Callable[[Session], T]) -> T:
        """Run ``fn(session)`` under the writer lock and commit; the one write path."""
        with self._write_lock, Session(self.engine, expire_on_commit=False) as session:
            result = fn(session)
            session.commit()
            return result

    def mark_interrupted(self) -> int:
        """At start-up: runs left queued or running by a previous process become ``interrupted``."""

        def _do(session: Session) -> int:
            rows = session.exec(select(RunRow).where(RunRow.status.in_(ACTIVE_STATUSES))).all()  # type: ignore[attr-defined]
            for row in rows:
                row.status = "interrupted"
                row.reason = "the server stopped while this run was " + ("queued" if row.started_at is None else "running")
                row.finished_at = utcnow()
                session.add(row)
            return len(rows)

        return self.write(_do)

    def dispose(self) -> None:
        self.engine.dispose()
