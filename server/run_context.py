"""What the run services share: the app's components, the visible-run read and the text check.

The concept modules (:mod:`server.run_create`, :mod:`server.history`, :mod:`server.live_facade`,
:mod:`server.exports`, :mod:`server.model_store`) each hold one :class:`RunContext`; the app factory
sets ``replicas`` and ``datasets`` on it after building them, and every module sees the change.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from server.db import Database, RunRow
from server.errors import NotFound, Unprocessable
from server.hub import StreamHub
from server.jobs import JobRunner
from server.live import LiveManager
from server.settings import Settings
from server.storage import SignalStore

if TYPE_CHECKING:
    from server.datasets import DatasetService
    from server.replicas import ReplicaCoordinator


@dataclass
class RunContext:
    """The storage, job runner, live manager and (when set) replica coordinator and dataset service."""

    settings: Settings
    db: Database
    hub: StreamHub
    jobs: JobRunner
    live: LiveManager
    store: SignalStore
    #: This replica's coordinator when the history is PostgreSQL shared by replicas, else None.
    replicas: ReplicaCoordinator | None = None
    #: The dataset service (set by the app factory); resolves ``dataset_identification`` documents.
    datasets: DatasetService | None = None

    def row(self, run_id: str) -> RunRow:
        """The run ``run_id`` as stored; a 404 when there is none or it is deleted."""
        with self.db.read() as session:
            row = session.get(RunRow, run_id)
        if row is None or row.deleted_at is not None:
            raise NotFound(f"no run with id {run_id!r}", field="id")
        return row


def refuse_nul(value: str | None, field: str) -> None:
    """Text columns cannot hold NUL on PostgreSQL; refuse it on every back end alike (422)."""
    if value and "\x00" in value:
        raise Unprocessable(f"{field} must not contain NUL (U+0000) characters", field=field)
