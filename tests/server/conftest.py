"""Fixtures of the server tests: an in-process client per test and real subprocess servers."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from server.testing import start_server, stop_server

TERMINAL = {"succeeded", "failed", "cancelled", "tripped", "interrupted"}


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


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    """Settings on a fresh data dir (fresh SQLite file) per test."""
    return Settings(data_dir=tmp_path / "data", max_workers=1, warm_up=True, max_run_duration_s=120.0)


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    """In-process client with the app's lifespan (worker pool) running."""
    with TestClient(create_app(settings)) as c:
        wait_for(lambda: c.get("/api/health").json()["workers_ready"], timeout_s=60, what="workers")
        yield c


@pytest.fixture(scope="module")
def live_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A real uvicorn server in a subprocess; batch jobs paced to 20× real time so they can be watched."""
    data = tmp_path_factory.mktemp("server-data")
    proc, base_url = start_server(data, env={"ENGINEBENCH_JOB_MAX_REALTIME_FACTOR": "20", "ENGINEBENCH_LIVE_LEASE_S": "30"})
    try:
        yield base_url
    finally:
        stop_server(proc)
