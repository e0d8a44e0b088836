"""Sweep members: one row per member of a ``sweep`` run.

Revision ID: 0002_sweep_members
Revises: 0001_baseline
Create Date: 2026-12-15
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002_sweep_members"
down_revision = "0001_baseline"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "sweep_members",
        sa.Column("sweep_id", sa.String(32), sa.ForeignKey("runs.id"), primary_key=True),
        sa.Column("member_index", sa.Integer(), primary_key=True),
        sa.Column("inputs", sa.JSON(), nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("reason", sa.String(), nullable=False),
        sa.Column("metrics", sa.JSON(), nullable=False),
        sa.Column("wall_s", sa.Float(), nullable=True),
        sa.Column("run_id", sa.String(32), nullable=True),
    )


def downgrade() -> None:
    op.drop_table("sweep_members")
