"""Sweep member runs name their sweep (``sweep_id``) instead of claiming to rerun it (``rerun_of``).

Revision ID: 0008_run_sweep_id
Revises: 0007_dataset_owner_quota
Create Date: 2026-12-22
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0008_run_sweep_id"
down_revision = "0007_dataset_owner_quota"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # plain ADD COLUMN (no batch table copy), so the runs table keeps 0006's partial list indexes as they are
    op.add_column("runs", sa.Column("sweep_id", sa.String(32), nullable=True))
    op.create_index("ix_runs_sweep_id", "runs", ["sweep_id"])
    # the member runs stored before this revision pointed at their sweep through rerun_of, and had no creator
    op.execute(
        "UPDATE runs SET sweep_id = rerun_of, rerun_of = NULL, "
        "created_by = (SELECT s.created_by FROM runs AS s WHERE s.id = runs.rerun_of) "
        "WHERE rerun_of IN (SELECT id FROM runs WHERE kind = 'sweep')"
    )


def downgrade() -> None:
    op.execute("UPDATE runs SET rerun_of = sweep_id WHERE sweep_id IS NOT NULL")
    op.drop_index("ix_runs_sweep_id", "runs")
    op.drop_column("runs", "sweep_id")
