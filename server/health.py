"""What ``/api/health`` checks, and the guard that refuses writes the server could not store.

Three checks, each named in the answer when it fails:

* ``database``: a real query (``SELECT count(*) FROM runs``) on a fresh connection, and for
  SQLite that the file is still the one the server opened (a deleted file keeps working
  through open connections, into an unlinked inode nobody will ever read);
* ``data_dir``: a file can be created in the signals directory and at least
  ``min_free_bytes`` are free;
* ``workers``: the pool is not broken and no worker process has died.

:class:`WriteGuard` applies the first two to every state-changing API request before it
runs: 503 when the database is gone, 507 when the disk is (nearly) full.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from sqlalchemy import text
from starlette.types import ASGIApp, Receive, Scope, Send

from server import schemas as S
from server.db import Database
from server.errors import error_response
from server.jobs import JobRunner
from server.settings import Settings

UNSAFE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})


def database_problem(db: Database) -> str | None:
    """Why the database cannot serve, or ``None``."""
    problem = db.file_problem()
    if problem:
        return problem
    try:
        with db.engine.connect() as conn:
            conn.execute(text("SELECT count(*) FROM runs")).scalar_one()
    except Exception as exc:
        return f"the database query failed: {type(exc).__name__}: {exc}"[:500]
    return None


def free_bytes(path: Path) -> int:
    """Free bytes on the file system holding ``path`` (for unprivileged users)."""
    return shutil.disk_usage(path).free


def disk_problem(settings: Settings) -> str | None:
    """Why the data directory cannot take new data (full, or not writable), or ``None``."""
    directory = settings.signals_dir
    try:
        free = free_bytes(directory)
    except OSError as exc:
        return f"the data directory {directory} cannot be read: {exc}"
    if free < settings.min_free_bytes:
        return (
            f"the disk of {directory} is full: {free / 1e6:.1f} MB free, min_free_bytes is {settings.min_free_bytes / 1e6:.1f} MB"
        )
    return None


def _writable_problem(directory: Path) -> str | None:
    try:
        fd, name = tempfile.mkstemp(dir=directory, prefix=".health.")
        os.close(fd)
        os.unlink(name)
    except OSError as exc:
        return f"the data directory {directory} is not writable: {exc}"
    return None


def health_report(settings: Settings, db: Database, jobs: JobRunner, live_sessions: int) -> S.Health:
    """Run every check; ``status`` is ``failing`` if any failed (``failing`` names them)."""
    worker = jobs.worker_problem() if jobs.ready.is_set() else None
    results = {
        "database": database_problem(db),
        "data_dir": disk_problem(settings) or _writable_problem(settings.signals_dir),
        "workers": worker,
    }
    ready_detail = "ready" if jobs.ready.is_set() else "warming up"
    checks = [
        S.HealthCheck(name=name, ok=problem is None, detail=problem or (ready_detail if name == "workers" else "ok"))  # type: ignore[arg-type]
        for name, problem in results.items()
    ]
    failing: list[str] = [c.name for c in checks if not c.ok]
    return S.Health(
        status="failing" if failing else "ok",
        workers_ready=jobs.ready.is_set(),
        active_jobs=jobs.active_count(),
        live_sessions=live_sessions,
        checks=checks,
        failing=failing,
    )


class WriteGuard:
    """Refuse API requests with 503 (database gone: reads too) and state-changing ones with 507 (disk full) before they run.

    A read of a deleted SQLite file re-created it empty: the history then answered a 500 ("no such
    table") or, for models, an empty list, as if nothing had been stored (found in review).
    """

    def __init__(self, app: ASGIApp, settings: Settings, db: Database) -> None:
        self.app = app
        self.settings = settings
        self.db = db

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        api = scope["type"] == "http" and scope["path"].startswith("/api/") and scope["path"] != "/api/health"
        if api and (problem := self.db.file_problem()):
            await error_response(
                503, "database_unavailable", f"{problem}; nothing can be read or stored, restart the server", "database"
            )(scope, receive, send)
            return
        if api and scope["method"] in UNSAFE_METHODS:
            full = disk_problem(self.settings)
            if full:
                await error_response(507, "insufficient_storage", f"{full}; nothing can be stored", "data_dir")(
                    scope, receive, send
                )
                return
        await self.app(scope, receive, send)
