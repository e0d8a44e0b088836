"""Baseline: the schema of main before Alembic (runs, models).

Revision ID: 0001_baseline
Revises:
Create Date: 2026-12-15

A database created by ``SQLModel.metadata.create_all`` before migrations existed has exactly
these tables and no ``alembic_version``; :func:`server.migrate.upgrade` stamps it with this
revision instead of creating the tables again.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0001_baseline"
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "runs",
        sa.Column("id", sa.String(32), primary_key=True),
        sa.Column("kind", sa.String(32), nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("label", sa.String(200), nullable=False),
        sa.Column("notes", sa.String(), nullable=False),
        sa.Column("config", sa.JSON(), nullable=False),
        sa.Column("seed", sa.Integer(), nullable=False),
        sa.Column("code_version", sa.String(), nullable=False),
        sa.Column("rerun_of", sa.String(32), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("wall_duration_s", sa.Float(), nullable=True),
        sa.Column("progress", sa.Float(), nullable=False),
        sa.Column("progress_message", sa.String(), nullable=False),
        sa.Column("reason", sa.String(), nullable=False),
        sa.Column("summary", sa.JSON(), nullable=False),
        sa.Column("events", sa.JSON(), nullable=False),
        sa.Column("signals_file", sa.String(), nullable=True),
        sa.Column("n_samples", sa.Integer(), nullable=False),
        sa.Column("sim_duration_s", sa.Float(), nullable=False),
    )
    for name in ("kind", "status", "label", "created_at"):
        op.create_index(f"ix_runs_{name}", "runs", [name])
    op.create_table(
        "models",
        sa.Column("id", sa.String(40), primary_key=True),
        sa.Column("run_id", sa.String(32), sa.ForeignKey("runs.id"), nullable=False),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("data", sa.JSON(), nullable=False),
    )
    op.create_index("ix_models_run_id", "models", ["run_id"])


def downgrade() -> None:
    op.drop_table("models")
    op.drop_table("runs")
