"""History list at scale: partial indexes matching the run list's filters and sorts (runs not deleted), the
deleted-runs index made partial the other way (so no planner reads it for ``deleted_at IS NULL``), and on
PostgreSQL trigram GIN indexes for the ``q`` search in label and notes where ``pg_trgm`` is available.

Revision ID: 0006_list_indexes
Revises: 0005_identity_audit
Create Date: 2026-12-15
"""

from __future__ import annotations

import logging

import sqlalchemy as sa
from alembic import op

from server.migrate import LIST_INDEXES, TRGM_INDEXES

revision = "0006_list_indexes"
down_revision = "0005_identity_audit"
branch_labels = None
depends_on = None

log = logging.getLogger(__name__)
_NOT_DELETED = sa.text("deleted_at IS NULL")
_DELETED = sa.text("deleted_at IS NOT NULL")


def upgrade() -> None:
    op.drop_index("ix_runs_deleted_at", "runs")
    op.drop_index("ix_runs_created_at", "runs")  # ix_runs_list_created leads with created_at
    op.create_index("ix_runs_trash", "runs", ["deleted_at"], sqlite_where=_DELETED, postgresql_where=_DELETED)
    for name, columns in LIST_INDEXES.items():
        op.create_index(name, "runs", list(columns), sqlite_where=_NOT_DELETED, postgresql_where=_NOT_DELETED)
    bind = op.get_bind()
    if bind.dialect.name != "postgresql":
        return
    if bind.execute(sa.text("SELECT 1 FROM pg_available_extensions WHERE name = 'pg_trgm'")).first() is None:
        log.warning("pg_trgm is not installed on this PostgreSQL server: the run list's text search scans")
        return
    try:
        with bind.begin_nested():  # a refused CREATE EXTENSION (no privilege) must not abort the migration
            bind.execute(sa.text("CREATE EXTENSION IF NOT EXISTS pg_trgm"))
    except sa.exc.DBAPIError as exc:
        log.warning("pg_trgm could not be enabled (%s): the run list's text search scans", exc.orig)
        return
    for name, column in TRGM_INDEXES.items():
        # fastupdate off: no pending list, whose size (until a vacuum merges it) makes the planner shun the index
        op.execute(f"CREATE INDEX {name} ON runs USING gin ({column} gin_trgm_ops) WITH (fastupdate = off)")


def downgrade() -> None:
    if op.get_bind().dialect.name == "postgresql":
        for name in TRGM_INDEXES:
            op.execute(f"DROP INDEX IF EXISTS {name}")
    for name in LIST_INDEXES:
        op.drop_index(name, "runs")
    op.drop_index("ix_runs_trash", "runs")
    op.create_index("ix_runs_created_at", "runs", ["created_at"])
    op.create_index("ix_runs_deleted_at", "runs", ["deleted_at"])
