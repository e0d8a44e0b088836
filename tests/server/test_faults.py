"""Faults: a damaged signal file, a deleted database, a full disk, two servers on one directory, kill -9.

A full disk is injected (``OSError(ENOSPC)`` from the write path, and a free-space reading of 0):
mounting a tmpfs or a loop file needs privileges this test suite does not assume.
"""

from __future__ import annotations

import errno
import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

import server.health
from server.app import create_app
from server.settings import Settings
from server.testing import start_server, stop_server
from tests.server.conftest import wait_for, wait_terminal

RUN = {"kind": "bench", "duration_s": 0.5}


@pytest.fixture(scope="module")
def faults_client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    settings = Settings(data_dir=tmp_path_factory.mktemp("faults"), max_workers=1, warm_up=False)
    with TestClient(create_app(settings)) as c:
        yield c


def _finished(client: TestClient) -> tuple[str, Path]:
    rid = client.post("/api/runs", json=RUN).json()["id"]
    body = wait_terminal(client, rid, timeout_s=60)
    assert body["status"] == "succeeded"
    settings: Settings = client.app.state.settings  # type: ignore[attr-defined]
    return rid, settings.signals_dir / f"{rid}.npz"


@pytest.mark.parametrize("damage", ["truncate", "missing", "replaced"])
def test_damaged_signal_file_fails_signals_and_exports_clearly_but_detail_loads(faults_client: TestClient, damage: str) -> None:
    rid, path = _finished(faults_client)
    if damage == "truncate":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    elif damage == "missing":
        path.unlink()
    else:  # a valid archive, but not the one stored: only the sha256 tells
        np.savez_compressed(path, time_s=np.arange(3.0), speed_rpm=np.zeros(3))
    detail = faults_client.get(f"/api/runs/{rid}")
    assert detail.status_code == 200
    body = detail.json()
    assert body["config"]["kind"] == "bench" and body["summary"] and body["status"] == "succeeded"
    for url in (f"/api/runs/{rid}/signals", f"/api/runs/{rid}/export.csv", f"/api/runs/{rid}/export.parquet"):
        r = faults_client.get(url)
        assert r.status_code == 409, (url, r.text)
        err = r.json()["error"]
        assert err["code"] == "signals_damaged" and err["field"] == "signals_file"
        expected = {"truncate": "sha256", "missing": "missing", "replaced": "sha256"}[damage]
        assert expected in err["message"] and rid in err["message"]


def test_stored_sha256_matches_the_file(faults_client: TestClient) -> None:
    import hashlib

    from server.db import RunRow

    rid, path = _finished(faults_client)
    with faults_client.app.state.service.db.read() as s:  # type: ignore[attr-defined]
        row = s.get(RunRow, rid)
    assert row is not None and row.signals_sha256 == hashlib.sha256(path.read_bytes()).hexdigest()


def test_full_disk_writes_fail_with_507_and_health_says_so(faults_client: TestClient, monkeypatch: pytest.MonkeyPatch) -> None:
    # 1. the server sees the disk full before writing: refused up front
    monkeypatch.setattr(server.health, "free_bytes", lambda _path: 1024)
    r = faults_client.post("/api/runs", json=RUN)
    assert r.status_code == 507 and r.json()["error"]["code"] == "insufficient_storage" and "full" in r.json()["error"]["message"]
    health = faults_client.get("/api/health")
    assert health.status_code == 503 and health.json()["failing"] == ["data_dir"]
    monkeypatch.undo()
    # 2. the disk fills during the write itself (ENOSPC from the database layer)
    db = faults_client.app.state.service.db  # type: ignore[attr-defined]

    def full(_fn: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(db, "write", full)
    r = faults_client.post("/api/runs", json=RUN)
    assert r.status_code == 507 and r.json()["error"]["code"] == "insufficient_storage"
    monkeypatch.undo()
    assert faults_client.get("/api/health").json()["status"] == "ok"


def test_deleted_database_refuses_writes_and_health_names_it(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path / "d", max_workers=1, warm_up=False)
    with TestClient(create_app(settings)) as c:
        assert c.get("/api/health").json()["status"] == "ok"
        for suffix in ("", "-wal", "-shm"):
            Path(f"{settings.data_dir / 'enginebench.sqlite3'}{suffix}").unlink(missing_ok=True)
        r = c.post("/api/runs", json=RUN)
        assert r.status_code == 503
        err = r.json()["error"]
        assert err["code"] == "database_unavailable" and err["field"] == "database" and "missing" in err["message"]
        health = c.get("/api/health")
        assert health.status_code == 503 and health.json()["failing"] == ["database"]
        assert "missing" in next(ch for ch in health.json()["checks"] if ch["name"] == "database")["detail"]
        # reads too (found in review: a read re-created the file empty, then the list was a 500 and models an
        # empty list, as if nothing had been stored)
        for path in ("/api/runs", "/api/models", "/api/datasets"):
            r = c.get(path)
            assert r.status_code == 503 and r.json()["error"]["code"] == "database_unavailable", (path, r.text)
        assert not (settings.data_dir / "enginebench.sqlite3").exists()


def test_a_second_server_on_the_same_data_directory_refuses_to_start(tmp_path: Path) -> None:
    first, _ = start_server(tmp_path, wait_for_workers=False, env={"ENGINEBENCH_WARM_UP": "false"})
    try:
        with pytest.raises(RuntimeError, match="server exited"):
            start_server(tmp_path, wait_for_workers=False, env={"ENGINEBENCH_WARM_UP": "false"})
        logs = "".join(p.read_text() for p in tmp_path.glob("server-*.log"))
        assert "is in use by another EngineBench server" in logs and f'"pid": {first.pid}' in logs
    finally:
        stop_server(first)


def test_serve_names_a_held_data_directory_or_port_at_once_without_a_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Found in review: a second ``enginebench serve`` on a held data directory printed uvicorn's traceback, and a
    port in use was reported only after about 9 s of start-up.  Both are now checked before uvicorn starts."""
    import socket

    from server.cli import main
    from server.datalock import DataDirLock
    from server.testing import free_port

    held = DataDirLock(tmp_path / "a", address="127.0.0.1:1")
    held.acquire()
    try:
        assert main(["serve", "--port", str(free_port()), "--data-dir", str(tmp_path / "a")]) == 2
    finally:
        held.release()
    err = capsys.readouterr().err
    assert err.startswith("error: the data directory") and "in use by another EngineBench server" in err
    assert "Traceback" not in err
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main(["serve", "--port", str(port), "--data-dir", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: port {port} on 127.0.0.1 is in use") and "--port" in err


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _nice(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[16])


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_workers_are_niced_and_kill_9_of_the_server_leaves_no_worker(tmp_path: Path) -> None:
    proc, _ = start_server(tmp_path, env={"ENGINEBENCH_MAX_WORKERS": "2", "ENGINEBENCH_WARM_UP": "false"})
    try:

        def pool_workers() -> list[int]:
            return [p for p in _children(proc.pid) if "spawn_main" in Path(f"/proc/{p}/cmdline").read_text()]

        def niced() -> list[int]:  # the initializer lowers the priority right after the interpreter starts
            pids = pool_workers()
            return pids if len(pids) == 2 and all(_nice(p) == 10 for p in pids) else []

        workers = wait_for(niced, what="two workers at nice 10")
        assert _nice(proc.pid) == 0  # the API process keeps its priority
        # the server dies by SIGKILL, alone (not its process group): no worker outlives it
        survivors = [p for p in workers if _alive(p)]
        assert len(survivors) == 2
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 10
        while any(_alive(p) for p in survivors) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [p for p in survivors if _alive(p)], "workers outlived their server"
    finally:
        stop_server(proc)


def test_health_names_a_dead_worker(tmp_path: Path) -> None:
    with TestClient(create_app(Settings(data_dir=tmp_path / "d", max_workers=1, warm_up=False))) as c:
        wait_for(lambda: c.get("/api/health").json()["workers_ready"], what="workers")
        pool = c.app.state.service.jobs._pool  # type: ignore[attr-defined]
        for pid in list(pool._processes):
            os.kill(pid, signal.SIGKILL)
        r = wait_for(lambda: (h := c.get("/api/health")).status_code == 503 and h, what="health 503")
        assert r.json()["failing"] == ["workers"]
        assert "died" in next(ch for ch in r.json()["checks"] if ch["name"] == "workers")["detail"] or "broken" in r.text
