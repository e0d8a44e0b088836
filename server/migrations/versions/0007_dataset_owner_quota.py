"""Datasets record who made them and are soft deleted like runs; stored bytes of datasets and of
run signal files, for the per-user storage quota.

Revision ID: 0007_dataset_owner_quota
Revises: 0006_list_indexes
Create Date: 2026-12-15
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0007_dataset_owner_quota"
down_revision = "0006_list_indexes"
branch_labels = None
depends_on = None

_TS = sa.DateTime(timezone=True)


def upgrade() -> None:
    # plain ADD COLUMN (no batch table copy), so the runs table keeps 0006's partial list indexes as they are
    op.add_column("datasets", sa.Column("created_by", sa.String(64), nullable=False, server_default=""))
    op.add_column("datasets", sa.Column("deleted_at", _TS, nullable=True))
    op.add_column("datasets", sa.Column("deleted_by", sa.String(64), nullable=True))
    op.add_column("datasets", sa.Column("stored_bytes", sa.Integer(), nullable=False, server_default="0"))
    op.create_index("ix_datasets_created_by", "datasets", ["created_by"])
    op.create_index("ix_datasets_deleted_at", "datasets", ["deleted_at"])
    op.add_column("runs", sa.Column("signals_bytes", sa.Integer(), nullable=False, server_default="0"))


def downgrade() -> None:
    op.drop_column("runs", "signals_bytes")
    op.drop_index("ix_datasets_deleted_at", "datasets")
    op.drop_index("ix_datasets_created_by", "datasets")
    for column in ("stored_bytes", "deleted_by", "deleted_at", "created_by"):
        op.drop_column("datasets", column)
