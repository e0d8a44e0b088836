"""Soft-deleted runs and datasets: the admin's retention period, restore, and the purge once it has passed.

``DELETE /api/runs/{id}`` only stamps ``deleted_at``; the run disappears from the history and
every run endpoint (404) but keeps its row, models and signals file.  An admin can restore it
until ``deleted_at + retention_days``; after that :meth:`Retention.purge` (at start-up and
every :data:`PURGE_PERIOD_S`) removes the row, its models and its file, and records that in the
audit log.  Datasets follow the same rule (``DELETE /api/datasets/{id}``, restored with
``POST /api/datasets/{id}/restore``; the purge removes the row and its data file).  The retention period is stored in the database (``server_config``) so an admin sets
it from the UI or the API.
"""

from __future__ import annotations

import logging
import threading
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from sqlalchemy import JSON, Column
from sqlmodel import Field, Session, SQLModel, col, select

from server import audit
from server.db import Database, DatasetRow, ModelRow, RunRow, SweepMemberRow, utcnow
from server.errors import NotFound
from server.storage import SignalStore

log = logging.getLogger(__name__)

DEFAULT_RETENTION_DAYS = 30.0
PURGE_PERIOD_S = 3600.0


class ConfigRow(SQLModel, table=True):
    """A server-wide value set at run time by an admin."""

    __tablename__ = "server_config"

    key: str = Field(primary_key=True, max_length=64)
    value: Any = Field(sa_column=Column(JSON, nullable=False))


def _aware(t: datetime) -> datetime:
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)


def _purge_entry(action: str, target: str, retention_days: float) -> audit.AuditRow:
    return audit.AuditRow(
        actor="system", role="admin", via="local", action=action, target=target, detail={"retention_days": retention_days}
    )


class Retention:
    """Retention setting, restore and purge of soft-deleted runs."""

    def __init__(self, db: Database, store: SignalStore, datasets_dir: Path) -> None:
        self.db = db
        self.store = store
        self.datasets_dir = datasets_dir
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def retention_days(self) -> float:
        with self.db.read() as s:
            row = s.get(ConfigRow, "retention_days")
        return float(row.value) if row is not None else DEFAULT_RETENTION_DAYS

    def set_retention_days(self, days: float) -> float:
        def _do(s: Session) -> None:
            row = s.get(ConfigRow, "retention_days") or ConfigRow(key="retention_days", value=days)
            row.value = days
            s.add(row)

        self.db.write(_do)
        return days

    def deleted(self) -> list[tuple[RunRow, datetime]]:
        """Soft-deleted runs, newest deletion first, with the time each will be purged."""
        keep = timedelta(days=self.retention_days())
        with self.db.read() as s:
            rows = s.exec(
                select(RunRow).where(col(RunRow.deleted_at).is_not(None)).order_by(col(RunRow.deleted_at).desc()).limit(500)
            ).all()
        return [(r, _aware(r.deleted_at) + keep) for r in rows if r.deleted_at is not None]

    def deleted_datasets(self) -> list[tuple[DatasetRow, datetime]]:
        """Soft-deleted datasets, newest deletion first, with the time each will be purged."""
        keep = timedelta(days=self.retention_days())
        with self.db.read() as s:
            rows = s.exec(
                select(DatasetRow)
                .where(col(DatasetRow.deleted_at).is_not(None))
                .order_by(col(DatasetRow.deleted_at).desc())
                .limit(500)
            ).all()
        return [(r, _aware(r.deleted_at) + keep) for r in rows if r.deleted_at is not None]

    def restore_dataset(self, dataset_id: str) -> None:
        """Undo a dataset's soft delete (404 if it is not deleted or already purged)."""

        def _do(s: Session) -> bool:
            row = s.get(DatasetRow, dataset_id)
            if row is None or row.deleted_at is None:
                return False
            row.deleted_at, row.deleted_by = None, None
            s.add(row)
            return True

        if not self.db.write(_do):
            raise NotFound(f"no deleted dataset with id {dataset_id!r} (never deleted, or already purged)", field="dataset_id")

    def restore(self, run_id: str) -> None:
        """Undo a soft delete (404 if the run is not deleted or already purged)."""

        def _do(s: Session) -> bool:
            row = s.get(RunRow, run_id)
            if row is None or row.deleted_at is None:
                return False
            row.deleted_at, row.deleted_by = None, None
            s.add(row)
            return True

        if not self.db.write(_do):
            raise NotFound(f"no deleted run with id {run_id!r} (never deleted, or already purged)", field="run_id")

    def purge(self, now: datetime | None = None) -> int:
        """Remove every run and dataset deleted longer ago than the retention period; returns how many."""
        return self._purge_runs(now) + self._purge_datasets(now)

    def _purge_datasets(self, now: datetime | None) -> int:
        cutoff = (now or utcnow()) - timedelta(days=self.retention_days())
        with self.db.read() as s:
            due = s.exec(
                select(DatasetRow.id, DatasetRow.data_file).where(
                    col(DatasetRow.deleted_at).is_not(None), col(DatasetRow.deleted_at) <= cutoff
                )
            ).all()
        for dataset_id, data_file in due:

            def _do(s: Session, dataset_id: str = dataset_id) -> None:
                row = s.get(DatasetRow, dataset_id)
                if row is not None:
                    s.delete(row)
                s.add(_purge_entry("dataset.purge", dataset_id, self.retention_days()))

            self.db.write(_do)
            if data_file:
                (self.datasets_dir / data_file).unlink(missing_ok=True)
        return len(due)

    def _purge_runs(self, now: datetime | None) -> int:
        cutoff = (now or utcnow()) - timedelta(days=self.retention_days())
        with self.db.read() as s:
            due = s.exec(
                select(RunRow.id, RunRow.signals_file).where(
                    col(RunRow.deleted_at).is_not(None), col(RunRow.deleted_at) <= cutoff
                )
            ).all()
        for run_id, signals_file in due:

            def _do(s: Session, run_id: str = run_id) -> None:
                for m in s.exec(select(ModelRow).where(ModelRow.run_id == run_id)).all():
                    s.delete(m)
                for member in s.exec(select(SweepMemberRow).where(SweepMemberRow.sweep_id == run_id)).all():
                    s.delete(member)  # a sweep's member rows go with it (they reference the run)
                row = s.get(RunRow, run_id)
                if row is not None:
                    s.delete(row)
                s.add(_purge_entry("run.purge", run_id, self.retention_days()))

            self.db.write(_do)
            if signals_file:
                self.store.delete(signals_file)
        return len(due)

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="retention-purge", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def _loop(self) -> None:
        while True:
            try:
                n = self.purge()
                if n:
                    log.info("purged %d deleted run(s) past their retention period", n)
            except Exception:
                log.exception("purging deleted runs failed")
            if self._stop.wait(PURGE_PERIOD_S):
                return
