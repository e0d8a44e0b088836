"""The run services routes call into, one module per concept, assembled on one object.

- :mod:`server.run_create`: validate, store and start a run; rerun one.
- :mod:`server.history`: the run list, one run in full, annotation and deletion.
- :mod:`server.live_facade`: cancel, and the live session's lease, commands, stop and actions
  (forwarded to the replica that runs the session).
- :mod:`server.exports`: a run's signal window and its exports.
- :mod:`server.model_store`: the stored models.

Each service validates against the domain, reads on its own sessions, writes through the
database's single writer path and raises :mod:`server.errors` exceptions.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from server.db import Database
from server.exports import RunSignals
from server.history import ListQuery, RunHistory
from server.hub import StreamHub
from server.jobs import JobRunner
from server.live import LiveManager
from server.live_facade import LiveFacade
from server.model_store import ModelStore
from server.run_context import RunContext
from server.run_create import RunCreation
from server.settings import Settings
from server.storage import SignalStore

if TYPE_CHECKING:
    from server.datasets import DatasetService
    from server.replicas import ReplicaCoordinator


class RunService:
    """The app's components and the run services over them (see the module docstring)."""

    def __init__(self, settings: Settings, db: Database, hub: StreamHub, jobs: JobRunner, live: LiveManager) -> None:
        self.ctx = RunContext(settings, db, hub, jobs, live, SignalStore(settings.signals_dir))
        self.models = ModelStore(db)
        self.creation = RunCreation(self.ctx, self.models)
        self.history = RunHistory(self.ctx)
        self.sessions = LiveFacade(self.ctx)
        self.signals = RunSignals(self.ctx)

    @property
    def settings(self) -> Settings:
        return self.ctx.settings

    @property
    def db(self) -> Database:
        return self.ctx.db

    @property
    def hub(self) -> StreamHub:
        return self.ctx.hub

    @property
    def jobs(self) -> JobRunner:
        return self.ctx.jobs

    @property
    def live(self) -> LiveManager:
        return self.ctx.live

    @property
    def store(self) -> SignalStore:
        return self.ctx.store

    @property
    def replicas(self) -> ReplicaCoordinator | None:
        """This replica's coordinator when the history is PostgreSQL shared by replicas, else None."""
        return self.ctx.replicas

    @replicas.setter
    def replicas(self, value: ReplicaCoordinator | None) -> None:
        self.ctx.replicas = value

    @property
    def datasets(self) -> DatasetService | None:
        """The dataset service (set by the app factory)."""
        return self.ctx.datasets

    @datasets.setter
    def datasets(self, value: DatasetService | None) -> None:
        self.ctx.datasets = value


__all__ = ["ListQuery", "RunService"]
