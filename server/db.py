"""Run history in SQL (sqlmodel): tables, engine set-up and the one writer path.

SQLite runs in WAL mode so readers never block the writer; every write goes through
:meth:`Database.write`, which serialises writers with one lock (SQLite allows a single
writer; a second writer would only meet ``database is locked``).  Readers open their own
short sessions with :meth:`Database.read`.  The URL is a setting, so PostgreSQL needs no
code change here beyond the SQLite pragmas, which are applied only to SQLite.

Hot read paths (the run list and one run) can use :class:`FastReader` instead of an ORM
session: raw ``sqlite3`` connections, one per thread, ``query_only``, selecting only the
columns a response needs.  Its queries are sub-millisecond, so the event loop may run them
inline; a progress handler interrupts one that runs longer than a deadline, and the caller
then repeats it in a worker thread without the deadline.  :attr:`Database.fast` is ``None``
for anything but a SQLite file, and every read then goes through the ORM as before.
"""

from __future__ import annotations

import sqlite3
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from datetime import UTC, datetime
from typing import Any, TypeVar

from sqlalchemy import JSON, Column, event
from sqlalchemy.dialects.sqlite.pysqlite import SQLiteDialect_pysqlite
from sqlalchemy.engine import Engine, make_url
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

    id: str = Field(primary_key=True, max_length=40)  # "<run id>-<k>"
    run_id: str = Field(index=True, foreign_key="runs.id", max_length=32)
    name: str = Field(default="", max_length=200)
    created_at: datetime = Field(default_factory=utcnow)
    data: dict[str, Any] = Field(sa_column=Column(JSON, nullable=False))


def _sqlite_pragmas(dbapi_conn: Any, _record: Any) -> None:
    # journal_mode=WAL is persistent in the file: set once in Database.__init__, not per connection
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA synchronous=NORMAL")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute("PRAGMA busy_timeout=5000")
    cur.close()


class ReadTooSlow(Exception):
    """A fast read overran its deadline and was interrupted; repeat it off the event loop."""


class FastReader:
    """Raw read-only SQLite access for the hot read paths: one connection per thread."""

    def __init__(self, path: str) -> None:
        self.path = path
        self._local = threading.local()
        dialect = SQLiteDialect_pysqlite()
        # the mapped column type's own conversions (sqlmodel's UTC-aware DateTime), so filter values
        # and results match the ORM path exactly
        dt_type = RunRow.__table__.c.created_at.type.dialect_impl(dialect)  # type: ignore[attr-defined]
        self.bind_datetime: Callable[[Any], Any] = dt_type.bind_processor(dialect) or (lambda v: v)
        self.parse_datetime: Callable[[Any], Any] = dt_type.result_processor(dialect, None) or (lambda v: v)

    def _conn(self) -> sqlite3.Connection:
        conn: sqlite3.Connection | None = getattr(self._local, "conn", None)
        if conn is None:
            conn = sqlite3.connect(self.path, timeout=10, isolation_level=None, check_same_thread=True)
            conn.execute("PRAGMA query_only=ON")
            conn.execute("PRAGMA cache_size=-16000")
            conn.execute("PRAGMA mmap_size=67108864")
            self._local.conn = conn
        return conn

    def query(self, sql: str, params: Sequence[Any] = (), *, deadline_s: float | None = None) -> list[tuple[Any, ...]]:
        """All rows of one statement; with ``deadline_s`` raise :class:`ReadTooSlow` if it runs longer."""
        return self.queries([(sql, params)], deadline_s=deadline_s)[0]

    def queries(
        self, statements: Sequence[tuple[str, Sequence[Any]]], *, deadline_s: float | None = None
    ) -> list[list[tuple[Any, ...]]]:
        """Several statements in one read transaction (one snapshot)."""
        conn = self._conn()
        if deadline_s is not None:
            end = time.perf_counter() + deadline_s
            conn.set_progress_handler(lambda: 1 if time.perf_counter() > end else 0, 2000)
        try:
            conn.execute("BEGIN")
            try:
                return [conn.execute(sql, params).fetchall() for sql, params in statements]
            finally:
                if conn.in_transaction:
                    conn.execute("COMMIT")
        except sqlite3.OperationalError as exc:
            if deadline_s is not None and ("interrupted" in str(exc) or "locked" in str(exc) or "busy" in str(exc)):
                raise ReadTooSlow(str(exc)) from exc
            raise
        finally:
            if deadline_s is not None:
                conn.set_progress_handler(None, 0)


class Database:
    """Engine plus the single writer lock."""

    def __init__(self, url: str) -> None:
        sa_url = make_url(url)
        is_sqlite = sa_url.get_backend_name() == "sqlite"
        kwargs: dict[str, Any] = {}
        if is_sqlite:
            kwargs = {"connect_args": {"check_same_thread": False, "timeout": 10}}
            if sa_url.database and sa_url.database != ":memory:":
                # enough pooled connections for the thread pool, so no connection is opened (and
                # configured) per request under load
                kwargs.update(pool_size=16, max_overflow=32, pool_pre_ping=False)
        self.engine: Engine = create_engine(url, **kwargs)
        if is_sqlite:
            event.listen(self.engine, "connect", _sqlite_pragmas)
            with self.engine.connect() as conn:
                conn.exec_driver_sql("PRAGMA journal_mode=WAL")
        self._write_lock = threading.Lock()
        #: Incremented after every committed write (cache validation for readers).
        self.generation = 0
        SQLModel.metadata.create_all(self.engine)
        self.fast: FastReader | None = None
        if is_sqlite and sa_url.database and sa_url.database != ":memory:" and not sa_url.query:
            self.fast = FastReader(sa_url.database)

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
            self.generation += 1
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
