"""Issue 13: the live-session and stored-bytes quotas hold under parallel requests, on SQLite and on PostgreSQL.

The check and the insert are one transaction under a per-user lock in the database
(``server.quotas.admit_run``, ``admit_stored_bytes``); before, 8 parallel posts let 4 live sessions
through a quota of 2, and 8 parallel uploads were all accepted against a stored-bytes quota.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from server import datasets, quotas
from server.app import create_app
from server.settings import Settings
from tests.server.auth_helpers import add_users, login, token_caller
from tests.server.conftest import TERMINAL, wait_for

N_PARALLEL = 8
QUOTA = 2


def test_parallel_live_session_posts_never_exceed_the_quota(
    tmp_path: Path, database_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    settings = Settings(
        data_dir=tmp_path / "d",
        database_url=database_url,
        auth="on",
        max_workers=1,
        warm_up=False,
        live_unattended_stop_s=0.0,
        max_live_sessions=16,  # the server-wide cap is not what stops them
        quota_live_sessions=QUOTA,
        api_threads=N_PARALLEL,  # all of them in their handlers at once (the default runs 2)
        retry_after_s=3,
    )
    # every request passes the early (unlocked) check together, as parallel requests do on a busy server:
    # the barrier holds each one until all have counted 0 live sessions, so only the locked re-check can refuse
    barrier = threading.Barrier(N_PARALLEL, timeout=20)
    early = quotas.check_live_sessions

    def early_then_wait(*args: object) -> None:
        early(*args)  # type: ignore[arg-type]
        barrier.wait()

    monkeypatch.setattr("server.run_create.check_live_sessions", early_then_wait)
    app = create_app(settings)
    add_users(app, {"op": "operator", "admin": "admin"})
    with TestClient(app) as client:
        caller, _ = token_caller(client, login(client, "op", "operator"))

        def post(_: int) -> tuple[int, str]:
            r = client.post("/api/runs", json={"kind": "live"}, headers=caller.headers)
            return r.status_code, r.text

        with ThreadPoolExecutor(N_PARALLEL) as pool:
            results = list(pool.map(post, range(N_PARALLEL)))
        codes = sorted(code for code, _ in results)
        assert codes == [201] * QUOTA + [429] * (N_PARALLEL - QUOTA), results
        refused = [text for code, text in results if code == 429]
        assert all('"field":"quota_live_sessions"' in t for t in refused), refused
        runs = client.get("/api/runs", params={"kind": "live"}, headers=caller.headers).json()["items"]
        assert len(runs) == QUOTA  # nothing was stored for the refused ones
        for run in runs:
            assert client.post(f"/api/runs/{run['id']}/cancel", headers=caller.headers).status_code == 202
        for run in runs:
            wait_for(
                lambda rid=run["id"]: client.get(f"/api/runs/{rid}", headers=caller.headers).json()["status"] in TERMINAL,
                timeout_s=30,
                what="the live session to end",
            )


def test_parallel_dataset_uploads_never_exceed_the_stored_bytes_quota(
    tmp_path: Path, database_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    settings = Settings(
        data_dir=tmp_path / "d", database_url=database_url, auth="on", max_workers=1, warm_up=False, api_threads=N_PARALLEL
    )
    body = b"time_s,x\n" + b"".join(f"{i / 10},{i}\n".encode() for i in range(50))
    # every upload passes the early (unlocked) check and parses its file before any of them is stored:
    # the barrier holds each one there until all have, so only the locked check at the insert can refuse
    barrier = threading.Barrier(N_PARALLEL, timeout=20)
    parse = datasets.read_table

    def parse_then_wait(*args: Any, **kwargs: Any) -> Any:
        table = parse(*args, **kwargs)
        barrier.wait()
        return table

    app = create_app(settings)
    add_users(app, {"eng": "engineer", "admin": "admin"})
    with TestClient(app) as client:
        caller, _ = token_caller(client, login(client, "eng", "engineer"))

        def upload(_: int = 0) -> tuple[int, str]:
            r = client.post("/api/datasets", files={"file": ("a.csv", body, "text/csv")}, headers=caller.headers)
            return r.status_code, r.text

        assert upload()[0] == 201
        one_bytes = quotas.stored_bytes(app.state.service.db, "eng")  # what one such upload stores
        assert one_bytes > 0
        settings.quota_stored_bytes = 3 * one_bytes  # admitted at 1 and 2 uploads' bytes, refused from 3 on
        monkeypatch.setattr(datasets, "read_table", parse_then_wait)
        with ThreadPoolExecutor(N_PARALLEL) as pool:
            results = list(pool.map(upload, range(N_PARALLEL)))
        codes = sorted(code for code, _ in results)
        assert codes == [201] * 2 + [429] * (N_PARALLEL - 2), results
        assert all('"field":"quota_stored_bytes"' in t for code, t in results if code == 429), results
        assert quotas.stored_bytes(app.state.service.db, "eng") == 3 * one_bytes  # nothing stored for the refused ones
        assert client.get("/api/datasets", headers=caller.headers).json()["total"] == 3
        stored = {p.name for p in settings.datasets_dir.iterdir()}
        assert len(stored) == 3 and all(n.endswith(".npz") for n in stored), stored  # no file left by a refused one


def test_quota_refusals_are_audited_like_403s(tmp_path: Path) -> None:
    settings = Settings(
        data_dir=tmp_path / "d",
        auth="on",
        max_workers=1,
        warm_up=False,
        live_unattended_stop_s=0.0,
        quota_live_sessions=1,
        quota_active_runs=2,
        quota_stored_bytes=1,  # the first upload is admitted (0 bytes stored), the next one is over it
        retry_after_s=4,
    )
    app = create_app(settings)
    add_users(app, {"op": "operator", "admin": "admin"})
    with TestClient(app) as client:
        op = login(client, "op", "operator")
        admin = login(client, "admin", "admin")

        def audit(action: str) -> list[dict[str, object]]:
            items: list[dict[str, object]] = admin.request(client, "GET", "/api/audit", params={"action": action}).json()["items"]
            return [e for e in items if e["action"] == action]

        live = op.request(client, "POST", "/api/runs", json={"kind": "live"})
        assert live.status_code == 201, live.text
        # refused by the service (the locked live-session check), then by the dependency (active runs)
        r = op.request(client, "POST", "/api/runs", json={"kind": "live"})
        assert r.status_code == 429 and r.json()["error"]["field"] == "quota_live_sessions"
        bench = op.request(client, "POST", "/api/runs", json={"kind": "bench", "duration_s": 300.0})
        assert bench.status_code == 201, bench.text
        r = op.request(client, "POST", "/api/runs", json={"kind": "bench", "duration_s": 1.0})
        assert r.status_code == 429 and r.json()["error"]["field"] == "quota_active_runs"
        body = b"time_s,x\n0,1\n0.1,2\n"
        first = op.request(client, "POST", "/api/datasets", files={"file": ("a.csv", body, "text/csv")})
        assert first.status_code == 201, first.text
        r = op.request(client, "POST", "/api/datasets", files={"file": ("a.csv", body, "text/csv")})
        assert r.status_code == 429 and r.json()["error"]["field"] == "quota_stored_bytes"

        refused = audit("refused.run.create")
        assert sorted(str(e["detail"]["field"]) for e in refused) == ["quota_active_runs", "quota_live_sessions"]  # type: ignore[index]
        assert all(e["actor"] == "op" and e["detail"]["status"] == 429 for e in refused)  # type: ignore[index]
        (upload,) = audit("refused.dataset.create")
        assert upload["detail"]["field"] == "quota_stored_bytes" and "quota is 1" in str(upload["detail"]["reason"])  # type: ignore[index]
        # exactly one state-change entry per run that was created, none for the refused ones
        assert len(audit("run.create")) == 2 and len(audit("dataset.create")) == 1
        for run in (live, bench):
            assert op.request(client, "POST", f"/api/runs/{run.json()['id']}/cancel").status_code == 202
