"""Sweep runs through the server: local pool (both back ends), cancel with partial results, Dask.

Oracle: the members' metrics equal :func:`engine_core.sweep.run_sweep_serially` of the same
sweep, run in this process (the simulations are deterministic for a given document, so equal
means bit-equal); the Dask test starts a real ``dask scheduler`` and ``dask worker`` processes
on 127.0.0.1 and SIGKILLs one worker process mid-sweep.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from engine_core.config import SweepConfig, parse_run_config
from engine_core.sweep import run_sweep_serially
from server.app import create_app
from server.settings import Settings
from tests.server.conftest import wait_for, wait_terminal

GRID = {
    "kind": "sweep",
    "label": "inertia x throttle",
    "base": {"kind": "bench", "duration_s": 1.0, "throttle": {"type": "constant", "value_deg": 5.0}},
    "grid": {"plant.shaft.inertia_kgm2": [0.1, 0.2], "throttle.value_deg": [3.0, 6.0]},
}
#: Slow enough members (120 s simulated, ~0.1 s of wall time each) to act on a sweep while it runs.
SLOW = {
    "kind": "sweep",
    "base": {"kind": "bench", "duration_s": 120.0, "throttle": {"type": "constant", "value_deg": 5.0}},
    "grid": {"seed": list(range(60))},
    "batch_size": 1,
}


def _reference(doc: dict[str, Any]) -> list[dict[str, float]]:
    cfg = parse_run_config(doc, max_duration_s=1000.0)
    assert isinstance(cfg, SweepConfig)
    return [r.metrics for r in run_sweep_serially(cfg, max_duration_s=1000.0)[1]]


def _members(client: TestClient, run_id: str) -> list[dict[str, Any]]:
    body = client.get(f"/api/runs/{run_id}/members").json()
    items: list[dict[str, Any]] = body["items"]
    assert body["total"] == len(items)
    return items


def test_grid_sweep_on_the_local_pool_matches_the_serial_reference(client: TestClient) -> None:
    r = client.post("/api/runs", json={**GRID, "keep_signals": True})
    assert r.status_code == 201, r.text
    run = wait_terminal(client, r.json()["id"])
    assert run["status"] == "succeeded" and run["progress"] == 1.0 and run["kind"] == "sweep"
    s = run["summary"]
    assert s["n_members"] == s["n_done"] == 4 and s["by_status"] == {"succeeded": 4} and s["executor"] == "local"
    members = _members(client, run["id"])
    assert [m["inputs"] for m in members] == [
        {"plant.shaft.inertia_kgm2": a, "throttle.value_deg": b} for a in (0.1, 0.2) for b in (3.0, 6.0)
    ]
    assert [m["metrics"] for m in members] == _reference(GRID)
    # each member is a run of its own with its signals (what the Sweep page links to)
    own = client.get(f"/api/runs/{members[3]['run_id']}").json()
    assert own["kind"] == "bench" and own["sweep_id"] == run["id"] and own["config"]["throttle"]["value_deg"] == 6.0
    assert own["rerun_of"] is None and own["created_by"] == run["created_by"]
    sig = client.get(f"/api/runs/{own['id']}/signals", params={"channels": "speed_rpm", "max_points": 50}).json()
    assert sig["n_samples"] == 1000
    assert client.get(f"/api/runs/{run['id']}/members", params={"status": "failed"}).json()["total"] == 0
    assert client.delete(f"/api/runs/{run['id']}").status_code == 204
    assert client.get(f"/api/runs/{run['id']}/members").status_code == 404


def test_members_of_a_run_that_is_not_a_sweep_is_a_409_wrong_kind(client: TestClient) -> None:
    rid = client.post("/api/runs", json={"kind": "bench", "duration_s": 0.1}).json()["id"]
    r = client.get(f"/api/runs/{rid}/members")
    assert r.status_code == 409 and r.json()["error"]["code"] == "wrong_kind" and "is a bench run" in r.json()["error"]["message"]
    r = client.post("/api/runs", json={**GRID, "grid": {"plant.shaft.inertia_kgm2": [0.0]}})
    assert r.status_code == 422 and r.json()["error"]["field"] == "grid.plant.shaft.inertia_kgm2", r.text


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_cancel_keeps_the_finished_members(client: TestClient) -> None:
    rid = client.post("/api/runs", json=SLOW).json()["id"]
    wait_for(
        lambda: (
            client.get(f"/api/runs/{rid}").json()["summary"]
            or sum(m["status"] == "succeeded" for m in _members(client, rid)) >= 3
        ),
        what="three members",
        timeout_s=60,
    )
    assert client.post(f"/api/runs/{rid}/cancel").status_code == 202
    run = wait_terminal(client, rid)
    assert run["status"] == "cancelled" and "cancelled by request" in run["reason"]
    members = _members(client, rid)
    done = [m for m in members if m["status"] == "succeeded"]
    assert 3 <= len(done) < 60 and {m["status"] for m in members} <= {"succeeded", "cancelled"}
    assert run["summary"]["n_done"] == len(done) and 0 < run["progress"] < 1
    reference = _reference({**SLOW, "grid": {"seed": [m["inputs"]["seed"] for m in done]}})
    assert [m["metrics"] for m in done] == reference  # partial results are real results


# --- Dask -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("database_url", ["postgresql"], indirect=True)
def test_sweep_on_dask_survives_a_killed_worker(dask_cluster: str, tmp_path: Path, database_url: str) -> None:
    from distributed import Client

    settings = Settings(
        data_dir=tmp_path / "data",
        database_url=database_url,
        max_workers=1,
        warm_up=False,
        max_run_duration_s=120.0,
        dask_scheduler=dask_cluster,
    )
    with TestClient(create_app(settings)) as client, Client(dask_cluster, set_as_default=False) as dask:
        rid = client.post("/api/runs", json=SLOW).json()["id"]
        wait_for(lambda: sum(m["status"] == "succeeded" for m in _members(client, rid)) >= 4, what="four members", timeout_s=90)
        pids = dask.run(os.getpid)
        victim = sorted(pids.values())[0]
        os.kill(victim, signal.SIGKILL)  # one worker process dies mid-sweep; its nanny starts a new one
        run = wait_terminal(client, rid, timeout_s=120)
        assert run["status"] == "succeeded", run["reason"]
        assert run["summary"]["executor"] == "dask" and run["summary"]["by_status"] == {"succeeded": 60}
        members = _members(client, rid)
        assert [m["inputs"]["seed"] for m in members] == list(range(60))
        assert [m["metrics"] for m in members] == _reference(SLOW)  # no member lost, none changed
        wait_for(lambda: len(dask.scheduler_info()["workers"]) == 2, what="the nanny to replace the worker", timeout_s=60)
        assert victim not in dask.run(os.getpid).values()
