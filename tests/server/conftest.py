"""Fixtures of the server tests: an in-process client per test and real subprocess servers."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from server.testing import POSTGRES_ADMIN_URL_ENV, free_port, postgres_database, postgres_reachable, start_server, stop_server

TERMINAL = {"succeeded", "failed", "cancelled", "tripped", "interrupted", "stopped", "e_stopped", "unattended", "shutdown"}


def wait_for(predicate: Callable[[], Any], *, timeout_s: float = 20.0, period_s: float = 0.05, what: str = "condition") -> Any:
    """Poll ``predicate`` until it returns a truthy value; fail after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(period_s)


def wait_terminal(client: httpx.Client | TestClient, run_id: str, timeout_s: float = 30.0) -> dict[str, Any]:
    """Poll ``GET /api/runs/{id}`` until the run has finished; returns its JSON."""

    def done() -> dict[str, Any] | None:
        body: dict[str, Any] = client.get(f"/api/runs/{run_id}").json()
        return body if body["status"] in TERMINAL else None

    result: dict[str, Any] = wait_for(done, timeout_s=timeout_s, what=f"run {run_id} to finish")
    return result


#: The history back ends every database-touching server test runs on.
BACKENDS = ("sqlite", "postgresql")


@contextlib.contextmanager
def backend_url(backend: str) -> Iterator[str]:
    """``""`` (the default SQLite file in the data dir) or a fresh PostgreSQL database, dropped after.

    An unreachable PostgreSQL skips the test on a developer's machine and fails it in CI (``CI=true``).
    """
    if backend == "sqlite":
        yield ""
        return
    why = postgres_reachable()
    if why is not None:
        message = f"PostgreSQL is not reachable ({why}); set {POSTGRES_ADMIN_URL_ENV} or run scripts/test.sh"
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(message)
        pytest.skip(message)
    with postgres_database() as url:
        yield url


@pytest.fixture(params=BACKENDS)
def database_url(request: pytest.FixtureRequest) -> Iterator[str]:
    """The run history of one test: SQLite file, or its own PostgreSQL database."""
    with backend_url(request.param) as url:
        yield url


@pytest.fixture
def settings(tmp_path: Path, database_url: str) -> Settings:
    """Settings on a fresh data dir and a fresh database (per back end) per test."""
    return Settings(data_dir=tmp_path / "data", database_url=database_url, max_workers=1, warm_up=True, max_run_duration_s=120.0)


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    """In-process client with the app's lifespan (worker pool) running."""
    with TestClient(create_app(settings)) as c:
        wait_for(lambda: c.get("/api/health").json()["workers_ready"], timeout_s=60, what="workers")
        yield c


@pytest.fixture(scope="module", params=BACKENDS)
def live_server(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A real uvicorn server in a subprocess (per back end); batch jobs paced to 20× real time so they can be watched."""
    with backend_url(request.param) as url:
        yield from _live_server(tmp_path_factory, url)


def _live_server(tmp_path_factory: pytest.TempPathFactory, database_url: str) -> Iterator[str]:
    data = tmp_path_factory.mktemp("server-data")
    env = {
        "ENGINEBENCH_JOB_MAX_REALTIME_FACTOR": "20",
        "ENGINEBENCH_LIVE_LEASE_S": "30",
        "ENGINEBENCH_DATABASE_URL": database_url,
    }
    proc, base_url = start_server(data, env=env)
    try:
        yield base_url
    finally:
        stop_server(proc)


# --- a real Dask cluster -----------------------------------------------------------------------


def _start(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    env = {**os.environ, "NUMBA_CACHE_DIR": os.environ.get("NUMBA_CACHE_DIR", str(Path(__file__).parents[2] / ".numba-cache"))}
    with log.open("ab") as fh:
        return subprocess.Popen(
            [sys.executable, "-m", *args], stdout=fh, stderr=subprocess.STDOUT, env=env, start_new_session=True
        )


def _stop(proc: subprocess.Popen[bytes]) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=5)


@pytest.fixture(scope="session")
def dask_cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """``dask scheduler`` plus ``dask worker --nworkers 2`` (nanny-managed) on 127.0.0.1."""
    logs = tmp_path_factory.mktemp("dask")
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    sched = _start(
        ["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"], logs / "scheduler.log"
    )
    workers = _start(
        [
            "distributed.cli.dask_worker",
            address,
            "--nworkers",
            "2",
            "--nthreads",
            "1",
            "--no-dashboard",
            "--host",
            "127.0.0.1",
            "--local-directory",
            str(logs),
        ],
        logs / "workers.log",
    )
    try:
        from distributed import Client

        with Client(address, timeout=30, set_as_default=False) as c:
            c.wait_for_workers(2, timeout=60)
        yield address
    finally:
        _stop(workers)
        _stop(sched)
