"""Schema migrations (Alembic, revisions in ``server/migrations/versions``) for SQLite and PostgreSQL.

:func:`upgrade` is what the server runs at start-up: it brings an empty or older database to
the newest revision this code knows, stamps a database made before migrations existed (tables
but no ``alembic_version``) with the baseline first, and refuses a database whose revision it
does not know (made by a newer EngineBench) with :class:`SchemaTooNew`.  On PostgreSQL the
check and upgrade hold an advisory lock, so replicas starting together migrate once.
Developers write a new revision with ``alembic revision --autogenerate -m "..."`` (``alembic.ini``
at the repository root); SQLite's ALTERs run in batch mode (table copy).
"""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import inspect, text
from sqlalchemy.engine import Connection, Engine

MIGRATIONS_DIR = Path(__file__).with_name("migrations")
BASELINE_REVISION = "0001_baseline"
#: Key of the PostgreSQL advisory lock held while migrating ("EBMIGRAT" as an int64).
_PG_LOCK_KEY = 0x45424D4947524154
#: The run list's indexes (revision 0006), partial on ``deleted_at IS NULL``: one per filter and sort of the
#: list, each ending in ``id`` (the sort's tie-break and the keyset cursor's second column).
LIST_INDEXES: dict[str, tuple[str, ...]] = {
    "ix_runs_list_created": ("created_at", "id"),
    "ix_runs_list_kind_created": ("kind", "created_at", "id"),
    "ix_runs_list_status_created": ("status", "created_at", "id"),
    "ix_runs_list_duration": ("sim_duration_s", "id"),
    "ix_runs_list_wall_duration": ("wall_duration_s", "id"),
}
#: Trigram GIN indexes for the list's ``q`` search: PostgreSQL only and only where ``pg_trgm`` could be
#: enabled, so they live outside the models (:func:`include_object` leaves them out of schema comparisons).
TRGM_INDEXES: dict[str, str] = {"ix_runs_label_trgm": "label", "ix_runs_notes_trgm": "notes"}


class SchemaTooNew(RuntimeError):
    """The database was migrated by a newer EngineBench than this one."""


def include_object(obj: object, name: str | None, type_: str, reflected: bool, compare_to: object) -> bool:
    """Alembic's filter for comparing the database with the models: the optional trigram indexes are not compared."""
    return not (type_ == "index" and name in TRGM_INDEXES)


def alembic_config() -> Config:
    """Alembic configuration pointing at the packaged revisions."""
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    return cfg


def head_revision() -> str:
    """The newest revision this code knows."""
    head = ScriptDirectory.from_config(alembic_config()).get_current_head()
    assert head is not None
    return head


def current_revision(conn: Connection) -> str | None:
    """The revision the database is at (``None``: never migrated)."""
    return MigrationContext.configure(conn).get_current_revision()


def upgrade(engine: Engine, revision: str = "head") -> str:
    """Migrate the database to ``revision`` (default the newest); returns the revision it ends at.

    Raises
    ------
    SchemaTooNew
        The database is at a revision unknown to this code.
    """
    cfg = alembic_config()
    script = ScriptDirectory.from_config(cfg)
    known = {rev.revision for rev in script.walk_revisions()}
    with engine.begin() as conn:
        if conn.dialect.name == "postgresql":
            conn.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": _PG_LOCK_KEY})
        current = current_revision(conn)
        if current is not None and current not in known:
            raise SchemaTooNew(
                f"the database {engine.url.render_as_string(hide_password=True)} is at schema revision {current!r}, "
                f"newer than this EngineBench knows (its newest is {script.get_current_head()!r}); "
                "upgrade EngineBench, or point it at another database"
            )
        cfg.attributes["connection"] = conn
        if current is None and inspect(conn).has_table("runs"):
            command.stamp(cfg, BASELINE_REVISION)  # made by create_all before migrations existed
        command.upgrade(cfg, revision)
        return current_revision(conn) or ""
