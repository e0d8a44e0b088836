"""Layer 3: SIGKILL the server during a long job; a restart keeps history and marks the job interrupted."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import httpx

from server.testing import start_server, stop_server
from tests.server.conftest import wait_for, wait_terminal


def test_restart_after_sigkill_marks_interrupted(tmp_path: Path) -> None:
    data = tmp_path / "data"
    env = {"ENGINEBENCH_JOB_MAX_REALTIME_FACTOR": "20", "ENGINEBENCH_MAX_WORKERS": "1"}
    proc, base = start_server(data, env=env)
    try:
        with httpx.Client(base_url=base, timeout=10) as http:
            done = http.post("/api/runs", json={"kind": "bench", "duration_s": 2.0, "label": "kept"}).json()["id"]
            before = wait_terminal(http, done)
            http.patch(f"/api/runs/{done}", json={"notes": "survives a crash"})
            long = http.post("/api/runs", json={"kind": "bench", "duration_s": 600.0}).json()["id"]
            queued = http.post("/api/runs", json={"kind": "bench", "duration_s": 600.0}).json()["id"]
            wait_for(lambda: http.get(f"/api/runs/{long}").json()["status"] == "running", what="long job running")
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        stop_server(proc)  # also ends the orphaned workers of that process group
    proc, base = start_server(data, env=env)
    try:
        with httpx.Client(base_url=base, timeout=10) as http:
            kept = http.get(f"/api/runs/{done}").json()
            assert kept["status"] == "succeeded" and kept["notes"] == "survives a crash"
            assert kept["n_samples"] == before["n_samples"] == 2000
            sig = http.get(f"/api/runs/{done}/signals", params={"max_points": 1_000_000}).json()
            assert sig["n_samples"] == 2000
            for rid, was in ((long, "running"), (queued, "queued")):
                run = http.get(f"/api/runs/{rid}").json()
                assert run["status"] == "interrupted"
                assert run["reason"] == f"the server stopped while this run was {was}"
            assert http.get("/api/runs", params={"status": "interrupted"}).json()["total"] == 2
            assert not list((data / "signals").glob("*.tmp"))
    finally:
        stop_server(proc)


def test_a_live_session_checkpoint_survives_sigkill(tmp_path: Path) -> None:
    """A running live session's signals are checkpointed, so a crash keeps them."""
    env = {"ENGINEBENCH_LIVE_CHECKPOINT_S": "0.5"}
    proc, base = start_server(tmp_path / "data", env=env)
    try:
        c = httpx.Client(base_url=base, timeout=10.0)
        run_id = c.post("/api/runs", json={"kind": "live", "realtime_factor": 5.0}).json()["id"]
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            if any((tmp_path / "data" / "signals").glob(f"{run_id}-checkpoint.npz")):
                break
            time.sleep(0.1)
        time.sleep(0.6)  # let the checkpoint's row update land too
        os.killpg(os.getpgid(proc.pid), signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        stop_server(proc)
    proc, base = start_server(tmp_path / "data", env=env)
    try:
        c = httpx.Client(base_url=base, timeout=10.0)
        run = c.get(f"/api/runs/{run_id}").json()
        assert run["status"] == "interrupted"
        assert run["n_samples"] > 0
        sig_doc = c.get(f"/api/runs/{run_id}/signals", params={"channels": "speed_rpm", "max_points": 100}).json()
        assert sig_doc["source"] == "stored" and len(sig_doc["channels"]["speed_rpm"]) > 10
    finally:
        stop_server(proc)


def test_a_graceful_shutdown_stores_running_jobs_as_shutdown_not_cancelled(tmp_path: Path) -> None:
    """Ctrl+C (or docker stop) ends a running batch job as ``shutdown``: nobody cancelled it."""
    data = tmp_path / "data"
    env = {"ENGINEBENCH_JOB_MAX_REALTIME_FACTOR": "20", "ENGINEBENCH_MAX_WORKERS": "1"}
    proc, base = start_server(data, env=env)
    try:
        with httpx.Client(base_url=base, timeout=10) as http:
            long = http.post("/api/runs", json={"kind": "bench", "duration_s": 600.0}).json()["id"]
            wait_for(lambda: http.get(f"/api/runs/{long}").json()["status"] == "running", what="long job running")
    finally:
        stop_server(proc)
    proc, base = start_server(data, env=env)
    try:
        with httpx.Client(base_url=base, timeout=10) as http:
            run = http.get(f"/api/runs/{long}").json()
            assert run["status"] == "shutdown", run
            assert run["reason"].startswith("the server shut down") and "by request" not in run["reason"]
    finally:
        stop_server(proc)
