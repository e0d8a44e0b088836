"""Run history in SQL (sqlmodel): tables, engine set-up and the one writer path.

SQLite runs in WAL mode so readers never block the writer; every write goes through
:meth:`Database.write`, which serialises writers with one lock (SQLite allows a single
writer; a second writer would only meet ``database is locked``).  Readers open their own
short sessions with :meth:`Database.read`.  The URL is a setting: SQLite (the default, a file
under the data directory) or PostgreSQL (``postgresql+psycopg://user@host:port/db``, shared by
several replicas); the same models and ORM queries serve both, and the schema is created and
migrated by Alembic (:mod:`server.migrate`) on either.

Hot read paths (the run list and one run) can use :class:`FastReader` instead of an ORM
session: raw ``sqlite3`` connections, one per thread, ``query_only``, selecting only the
columns a response needs.  Its queries are sub-millisecond, so the event loop may run them
inline; a progress handler interrupts one that runs longer than a deadline, and the caller
then repeats it in a worker thread without the deadline.  :attr:`Database.fast` is ``None``
for anything but a SQLite file, and every read then goes through the ORM as before.
"""

from __future__ import annotations

import os
import sqlite3
import threading
import time
from collections.abc import Callable, Collection, Iterator, Sequence
from contextlib import contextmanager
from datetime import UTC, datetime
from typing import Any, TypeVar, get_args

from sqlalchemy import JSON, Column, Index, event, text
from sqlalchemy.dialects.sqlite.pysqlite import SQLiteDialect_pysqlite
from sqlalchemy.engine import Engine, make_url
from sqlmodel import Field, Session, SQLModel, create_engine, select

from server.errors import ServiceUnavailable
from server.migrate import LIST_INDEXES, upgrade
from server.schemas import RunStatusName

T = TypeVar("T")

#: Statuses a run can have; all but the first two are terminal.  A live session's end is its own
#: status: ``stopped`` (operator), ``e_stopped``, ``tripped``, ``unattended`` (watchdog),
#: ``cancelled``, ``shutdown``, ``failed``; ``succeeded`` only when it ran to its limit.
RUN_STATUSES: tuple[str, ...] = get_args(RunStatusName)
ACTIVE_STATUSES = ("queued", "running")


def utcnow() -> datetime:
    """Timezone-aware now (UTC)."""
    return datetime.now(UTC)


class RunRow(SQLModel, table=True):
    """One run of any kind: its config, state, timings and results."""

    __tablename__ = "runs"
    __table_args__ = (
        *(
            Index(name, *cols, sqlite_where=text("deleted_at IS NULL"), postgresql_where=text("deleted_at IS NULL"))
            for name, cols in LIST_INDEXES.items()
        ),
        Index(
            "ix_runs_trash",
            "deleted_at",
            sqlite_where=text("deleted_at IS NOT NULL"),
            postgresql_where=text("deleted_at IS NOT NULL"),
        ),
    )

    id: str = Field(primary_key=True, max_length=32)
    kind: str = Field(index=True, max_length=32)
    status: str = Field(index=True, max_length=16)
    label: str = Field(default="", index=True, max_length=200)
    notes: str = Field(default="")
    config: dict[str, Any] = Field(sa_column=Column(JSON, nullable=False))
    seed: int = 0
    code_version: str = ""
    rerun_of: str | None = Field(default=None, max_length=32)
    sweep_id: str | None = Field(default=None, max_length=32, index=True, description="the sweep this run is a member of")
    created_at: datetime = Field(default_factory=utcnow)  # indexed with the list's sorts (LIST_INDEXES)
    started_at: datetime | None = None
    finished_at: datetime | None = None
    wall_duration_s: float | None = None
    progress: float = 0.0
    progress_message: str = ""
    reason: str = ""
    summary: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))
    events: list[dict[str, Any]] = Field(default_factory=list, sa_column=Column(JSON, nullable=False))
    signals_file: str | None = None
    signals_sha256: str | None = Field(default=None, max_length=64)
    n_samples: int = 0
    sim_duration_s: float = 0.0
    replica_id: str | None = Field(default=None, max_length=32, description="the server replica running it (PostgreSQL)")
    created_by: str = Field(default="", index=True, max_length=64)
    deleted_at: datetime | None = None  # indexed where set (ix_runs_trash): the retention's reads
    deleted_by: str | None = Field(default=None, max_length=64)
    signals_bytes: int = Field(default=0, description="size of the signals file [bytes] (storage quota)")


def update_run_row(
    session: Session, run_id: str, fields: dict[str, Any], *, only_if_status: Collection[str] | None = None
) -> RunRow | None:
    """Load run ``run_id`` in ``session``, set ``fields`` on it and add it back: the one run-row update.

    Returns the row, or ``None`` (nothing changed) when there is no such run or its status is not in
    ``only_if_status``.  An unknown field name is a programming error (``AttributeError``), never a silent no-op.
    """
    unknown = [name for name in fields if name not in RunRow.model_fields]
    if unknown:
        raise AttributeError(f"RunRow has no field(s) {', '.join(unknown)}")
    row = session.get(RunRow, run_id)
    if row is None or (only_if_status is not None and row.status not in only_if_status):
        return None
    for name, value in fields.items():
        setattr(row, name, value)
    session.add(row)
    return row


class ModelRow(SQLModel, table=True):
    """One identified model produced by a run."""

    __tablename__ = "models"

    id: str = Field(primary_key=True, max_length=40)  # "<run id>-<k>"
    run_id: str = Field(index=True, foreign_key="runs.id", max_length=32)
    name: str = Field(default="", max_length=200)
    created_at: datetime = Field(default_factory=utcnow)
    data: dict[str, Any] = Field(sa_column=Column(JSON, nullable=False))
    created_by: str = Field(default="", max_length=64)


class DatasetRow(SQLModel, table=True):
    """One stored measurement (uploaded file or a run turned into a dataset) and its channel mapping."""

    __tablename__ = "datasets"

    id: str = Field(primary_key=True, max_length=32)
    name: str = Field(default="", index=True, max_length=200)
    notes: str = Field(default="")
    created_at: datetime = Field(default_factory=utcnow, index=True)
    file_name: str = Field(default="", max_length=500)
    file_format: str = Field(default="", max_length=16)
    size_bytes: int = 0
    sha256: str = Field(default="", max_length=64)
    source_run_id: str | None = Field(default=None, max_length=32)
    n_samples: int = 0
    dt_s: float = 0.0
    channels: list[dict[str, Any]] = Field(default_factory=list, sa_column=Column(JSON, nullable=False))
    mapping: dict[str, Any] | None = Field(default=None, sa_column=Column(JSON, nullable=True))
    import_notes: list[str] = Field(default_factory=list, sa_column=Column(JSON, nullable=False))
    data_file: str = Field(default="", max_length=200)
    stored_bytes: int = Field(default=0, description="size of the stored data file [bytes] (storage quota)")
    created_by: str = Field(default="", index=True, max_length=64)
    deleted_at: datetime | None = Field(default=None, index=True)
    deleted_by: str | None = Field(default=None, max_length=64)


class SweepMemberRow(SQLModel, table=True):
    """One member of a sweep run: the varied fields' values, its status and key metrics."""

    __tablename__ = "sweep_members"

    sweep_id: str = Field(primary_key=True, foreign_key="runs.id", max_length=32)
    member_index: int = Field(primary_key=True)
    inputs: dict[str, Any] = Field(sa_column=Column(JSON, nullable=False))
    status: str = Field(default="queued", max_length=16)
    reason: str = ""
    metrics: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))
    wall_s: float | None = None
    run_id: str | None = Field(default=None, max_length=32, description="the member's own run, when its signals are kept")


class ReplicaRow(SQLModel, table=True):
    """One ``enginebench serve`` process sharing a PostgreSQL history; alive while it heartbeats."""

    __tablename__ = "replicas"

    id: str = Field(primary_key=True, max_length=32)
    host: str = Field(default="", max_length=255)
    pid: int = 0
    started_at: datetime = Field(default_factory=utcnow)
    heartbeat_at: datetime = Field(default_factory=utcnow, index=True)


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
        elif sa_url.get_backend_name() == "postgresql":
            kwargs = {"pool_size": 16, "max_overflow": 32, "pool_pre_ping": True}
        self.engine: Engine = create_engine(url, **kwargs)
        #: True when other processes (replicas) may write the same database: no caching on generation.
        self.shared = not is_sqlite
        if is_sqlite:
            event.listen(self.engine, "connect", _sqlite_pragmas)
            with self.engine.connect() as conn:
                conn.exec_driver_sql("PRAGMA journal_mode=WAL")
        self._write_lock = threading.Lock()
        #: Called with the session after each write's ``fn`` and before its commit (the audit trail adds
        #: the request's entry there, so the entry and the change commit together or not at all).
        self.before_commit: Callable[[Session], None] | None = None
        #: Incremented after every committed write (cache validation for readers).
        self.generation = 0
        upgrade(self.engine)
        self.fast: FastReader | None = None
        if is_sqlite and sa_url.database and sa_url.database != ":memory:" and not sa_url.query:
            self.fast = FastReader(sa_url.database)
        #: The SQLite file and its identity (device, inode): a deleted or replaced file is noticed.
        self.file_path: str | None = sa_url.database if is_sqlite and sa_url.database not in (None, "", ":memory:") else None
        self._file_id = self._stat_id()

    def _stat_id(self) -> tuple[int, int] | None:
        if self.file_path is None:
            return None
        try:
            st = os.stat(self.file_path)
        except FileNotFoundError:
            return None
        return st.st_dev, st.st_ino

    def file_problem(self) -> str | None:
        """Why the SQLite file is unusable (deleted or replaced while the server runs), or ``None``."""
        if self.file_path is None:
            return None
        now = self._stat_id()
        if now is None:
            return f"the database file {self.file_path} is missing (deleted while the server runs)"
        if now != self._file_id:
            return f"the database file {self.file_path} was replaced while the server runs"
        return None

    @contextmanager
    def read(self) -> Iterator[Session]:
        """A short read-only session of the caller's own."""
        with Session(self.engine, expire_on_commit=False) as session:
            yield session

    def write(self, fn: Callable[[Session], T]) -> T:
        """Run ``fn(session)`` under the writer lock and commit; the one write path."""
        problem = self.file_problem()
        if problem:
            raise ServiceUnavailable(f"{problem}; nothing can be stored, restart the server", field="database")
        with self._write_lock, Session(self.engine, expire_on_commit=False) as session:
            result = fn(session)
            if self.before_commit is not None:
                self.before_commit(session)
            session.commit()
            self.generation += 1
            return result

    def update_run(self, run_id: str, *, only_if_status: Collection[str] | None = None, **fields: Any) -> bool:
        """Set ``fields`` on run ``run_id`` in one write (:func:`update_run_row`); ``False`` when nothing changed."""
        return self.write(lambda s: update_run_row(s, run_id, fields, only_if_status=only_if_status) is not None)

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
