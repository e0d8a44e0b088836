"""Regressions of the security review of issue 13: each test fails on the code before its fix.

Dataset ownership and soft delete, the login throttle per (user, address), an upload refused
before its body is read, created ids and refusals in the audit log, control characters in free
text, password change and reset, the ``Secure`` cookie flag, the default host list, the audit
filter's literal ``%``/``_``, upload temp paths kept out of messages, and the per-user quotas.
"""

from __future__ import annotations

import asyncio
import io
import sys
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Literal

import pytest
from argon2 import PasswordHasher
from fastapi import FastAPI
from fastapi.testclient import TestClient
from sqlmodel import select

from server.app import create_app
from server.audit import AuditRow
from server.settings import Settings
from server.throttle import Throttle
from tests.server.auth_helpers import PASSWORD, Caller, add_users, login, token_caller
from tests.server.conftest import TERMINAL, wait_for

USERS = {
    "admin1": "admin",
    "engineer1": "engineer",
    "engineer2": "engineer",
    "viewer1": "viewer",
    "operator1": "operator",
    "operator2": "operator",
}
CSV = b"time_s [s],throttle_deg [deg],engine_torque_nm [Nm]\n" + b"".join(
    f"{k * 0.01:.2f},{5 + (k % 7) * 0.1:.1f},{60 + (k % 5):.1f}\n".encode() for k in range(300)
)


class World:
    def __init__(self, client: TestClient) -> None:
        self.client = client
        self.who = {name: login(client, name, role) for name, role in USERS.items()}

    @property
    def app(self) -> FastAPI:
        return self.client.app  # type: ignore[return-value]

    def call(self, name: str, method: str, path: str, **kw: Any) -> Any:
        return self.who[name].request(self.client, method, path, **kw)

    def upload(self, user: str = "engineer1", *, file_name: str = "log.csv", body: bytes = CSV, **data: str) -> Any:
        return self.call(user, "POST", "/api/datasets", files={"file": (file_name, body, "text/csv")}, data=data)

    def dataset(self, owner: str = "engineer1") -> str:
        r = self.upload(owner)
        assert r.status_code == 201, r.text
        return str(r.json()["id"])

    def finished_run(self, owner: str = "engineer1") -> str:
        rid: str = self.call(owner, "POST", "/api/runs", json={"kind": "bench", "duration_s": 0.2}).json()["id"]
        wait_for(
            lambda: self.call("viewer1", "GET", f"/api/runs/{rid}").json()["status"] in TERMINAL, timeout_s=90, what=f"run {rid}"
        )
        return rid

    def audit(self, **params: Any) -> dict[str, Any]:
        page: dict[str, Any] = self.call("admin1", "GET", "/api/audit", params={"limit": 1000, **params}).json()
        return page


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Iterator[World]:
    settings = Settings(
        data_dir=tmp_path_factory.mktemp("review"), auth="on", max_workers=1, warm_up=False, live_unattended_stop_s=0.0
    )
    app = create_app(settings)
    add_users(app, USERS)
    with TestClient(app) as client:
        yield World(client)


# --- 1. datasets have an owner; delete is soft, restorable, purged after the retention period ----------
def test_datasets_record_their_owner_and_only_the_owner_or_an_admin_changes_them(world: World) -> None:
    did = world.dataset("engineer1")
    assert world.call("viewer1", "GET", f"/api/datasets/{did}").json()["created_by"] == "engineer1"
    listed = world.call("viewer1", "GET", "/api/datasets", params={"limit": 500}).json()["items"]
    assert next(d for d in listed if d["id"] == did)["created_by"] == "engineer1"
    for method, kw in (("PATCH", {"json": {"name": "mine now"}}), ("DELETE", {})):
        r = world.call("engineer2", method, f"/api/datasets/{did}", **kw)
        assert r.status_code == 403, r.text
        assert r.json()["error"]["field"] == "dataset_id" and "engineer1" in r.json()["error"]["message"]
    assert world.call("viewer1", "GET", f"/api/datasets/{did}").json()["name"] == "log"  # unchanged
    assert world.call("engineer1", "PATCH", f"/api/datasets/{did}", json={"name": "own"}).status_code == 200
    assert world.call("admin1", "PATCH", f"/api/datasets/{did}", json={"name": "by admin"}).status_code == 200
    # from a run, too
    rid = world.finished_run("engineer2")
    r = world.call("engineer2", "POST", "/api/datasets/from-run", json={"run_id": rid})
    assert r.status_code == 201 and r.json()["created_by"] == "engineer2"


def test_dataset_delete_is_soft_restorable_and_purged_after_retention(world: World) -> None:
    did = world.dataset("engineer1")
    data_dir = world.app.state.settings.datasets_dir
    files_before = {p.name for p in data_dir.glob("*.npz")}
    assert f"{did}.npz" in files_before
    assert world.call("engineer1", "DELETE", f"/api/datasets/{did}").status_code == 204
    assert world.call("viewer1", "GET", f"/api/datasets/{did}").status_code == 404
    assert world.call("engineer1", "PATCH", f"/api/datasets/{did}", json={"name": "x"}).status_code == 404
    assert did not in [d["id"] for d in world.call("viewer1", "GET", "/api/datasets", params={"limit": 500}).json()["items"]]
    r = world.call("engineer1", "POST", "/api/runs", json={"kind": "dataset_identification", "dataset_id": did})
    assert r.status_code == 422 and r.json()["error"]["field"] == "dataset_id"
    assert (data_dir / f"{did}.npz").is_file()  # kept until the purge
    deleted = world.call("admin1", "GET", "/api/admin/deleted-datasets").json()
    entry = next(d for d in deleted if d["id"] == did)
    assert entry["deleted_by"] == "engineer1" and entry["created_by"] == "engineer1" and entry["purge_at"] > entry["deleted_at"]
    assert world.call("engineer1", "POST", f"/api/datasets/{did}/restore").status_code == 403  # admins restore
    assert world.call("admin1", "POST", f"/api/datasets/{did}/restore").status_code == 204
    assert world.call("viewer1", "GET", f"/api/datasets/{did}").status_code == 200
    # past the retention period the purge removes row and file, and says so in the audit log
    assert world.call("engineer1", "DELETE", f"/api/datasets/{did}").status_code == 204
    assert world.call("admin1", "PUT", "/api/admin/retention", json={"retention_days": 0}).status_code == 200
    try:
        assert world.app.state.retention.purge() >= 1
    finally:
        world.call("admin1", "PUT", "/api/admin/retention", json={"retention_days": 30})
    assert not (data_dir / f"{did}.npz").exists()
    assert world.call("admin1", "POST", f"/api/datasets/{did}/restore").status_code == 404
    purged = world.audit(action="dataset.purge", target=did)
    assert purged["total"] == 1 and purged["items"][0]["actor"] == "system"


# --- 3. login throttle per (user name, address), with a higher per-address bound -----------------------
def test_login_throttle_is_per_user_and_address_with_a_higher_address_bound(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path / "d", auth="on", login_max_failed_attempts=3, login_max_address_failed_attempts=7)
    app = create_app(settings)
    add_users(app, {"alice": "engineer", "bob": "engineer", "carol": "engineer"})
    c = TestClient(app)

    def attempt(user: str, password: str = "wrong-password") -> int:
        c.cookies.clear()
        return c.post("/api/auth/login", json={"username": user, "password": password}).status_code

    assert [attempt("alice") for _ in range(3)] == [401, 401, 401]
    r = c.post("/api/auth/login", json={"username": "alice", "password": PASSWORD})
    assert r.status_code == 429 and int(r.headers["retry-after"]) > 0 and "'alice'" in r.json()["error"]["message"]
    # a second user behind the same address (every TestClient request comes from 'testclient') still logs in
    assert attempt("bob", PASSWORD) == 200
    # the address's own bound: 3 (alice) + 4 more failures = 7 from this address, then everyone waits
    assert [attempt("bob") for _ in range(3)] == [401, 401, 401]
    assert attempt("carol") == 401
    r = c.post("/api/auth/login", json={"username": "carol", "password": PASSWORD})
    assert r.status_code == 429 and "from this address" in r.json()["error"]["message"]

    # a throttled attempt checks no password and writes no audit row (400 of them added 400 rows);
    # a typed name no account could have is logged escaped: no bidi reordering, no formula, no forged line
    def failed_actors(application: FastAPI) -> list[str]:
        with application.state.service.db.read() as db:
            return [r.actor for r in db.exec(select(AuditRow).where(AuditRow.action == "auth.login_failed")).all()]

    before = len(failed_actors(app))
    assert [attempt("carol") for _ in range(5)] == [429] * 5
    assert len(failed_actors(app)) == before
    fresh = create_app(settings.model_copy(update={"data_dir": tmp_path / "e", "login_max_address_failed_attempts": 1000}))
    typed_names = ("adm\u202enimda", '=HYPERLINK("http://evil.example","x")', "a\r\nfake,row")
    for typed in typed_names:
        assert TestClient(fresh).post("/api/auth/login", json={"username": typed, "password": "x" * 8}).status_code == 401
    actors = failed_actors(fresh)
    assert len(actors) == len(typed_names) and all(a.isascii() and a.isprintable() and a[0] == "'" for a in actors), actors


N_PARALLEL_LOGINS = 16


@pytest.mark.parametrize("throttle", ["per_user", "per_address"])
def test_parallel_failed_logins_check_exactly_the_throttles_limit_of_passwords(tmp_path: Path, throttle: str) -> None:
    """Found by the security review: 55 parallel logins had their passwords checked against a limit of 50,
    since each checked the count before any of them had failed. The throttle now counts an attempt as it
    checks it; the barrier holds every admitted password check until ``limit`` of them are under way at once."""
    limit = 6
    per_user = throttle == "per_user"
    settings = Settings(
        data_dir=tmp_path / "d",
        auth="on",
        max_workers=1,
        warm_up=False,
        login_max_failed_attempts=limit if per_user else 1000,
        login_max_address_failed_attempts=1000 if per_user else limit,
        api_threads=N_PARALLEL_LOGINS,  # every login in its handler at once (the default runs 2)
    )
    app = create_app(settings)
    add_users(app, {"alice": "engineer", "admin": "admin"})
    barrier = threading.Barrier(limit, timeout=60)
    checked: list[str] = []

    class CountingHasher(PasswordHasher):
        def verify(self, hash: str | bytes, password: str | bytes) -> Literal[True]:
            checked.append(str(password))
            barrier.wait()  # a check beyond the limit finds no partners and fails the request
            return super().verify(hash, password)

    app.state.identity.hasher = CountingHasher()
    with TestClient(app) as c:

        def attempt(i: int) -> int:
            name = "alice" if per_user else f"user{i}"  # per address: any user name counts
            return c.post("/api/auth/login", json={"username": name, "password": f"wrong-{i}"}).status_code

        with ThreadPoolExecutor(N_PARALLEL_LOGINS) as pool:
            codes = sorted(pool.map(attempt, range(N_PARALLEL_LOGINS)))
        assert codes == [401] * limit + [429] * (N_PARALLEL_LOGINS - limit), codes
        assert len(checked) == limit
        with app.state.service.db.read() as db:
            failed = db.exec(select(AuditRow).where(AuditRow.action == "auth.login_failed")).all()
        assert len(failed) == limit  # one row per password checked, none for a throttled attempt


# --- 4. an upload is refused before its body is read -----------------------------------------------------
async def _asgi_post(app: FastAPI, path: str, headers: list[tuple[bytes, bytes]], chunks: list[bytes]) -> tuple[int, int]:
    """POST ``chunks`` to ``app`` as one streamed body; returns (status, how many chunks the app pulled)."""
    pulled = 0
    status = 0

    async def receive() -> dict[str, Any]:
        nonlocal pulled
        if pulled < len(chunks):
            pulled += 1
            return {"type": "http.request", "body": chunks[pulled - 1], "more_body": pulled < len(chunks)}
        await asyncio.sleep(3600)  # a client that has sent everything waits for the answer
        return {"type": "http.disconnect"}

    async def send(message: dict[str, Any]) -> None:
        nonlocal status
        if message["type"] == "http.response.start":
            status = message["status"]

    scope = {
        "type": "http",
        "asgi": {"version": "3.0"},
        "http_version": "1.1",
        "method": "POST",
        "scheme": "http",
        "path": path,
        "raw_path": path.encode(),
        "query_string": b"",
        "root_path": "",
        "headers": headers,
        "client": ("testclient", 50000),
        "server": ("testserver", 80),
    }
    await asyncio.wait_for(app(scope, receive, send), timeout=120)  # type: ignore[arg-type]
    return status, pulled


def test_a_viewers_upload_is_refused_before_the_body_is_read(world: World) -> None:
    boundary = "bOuNdArY"
    chunk = b"x" * (1 << 20)
    head = f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="big.csv"\r\n'
    chunks = [f"{head}Content-Type: text/csv\r\n\r\n".encode(), *[chunk] * 64, f"\r\n--{boundary}--\r\n".encode()]
    # 64 MiB in a well-formed form, under max_dataset_bytes: only the role check can stop it early

    def headers(caller: Caller) -> list[tuple[bytes, bytes]]:
        return [
            (b"host", b"testserver"),
            (b"content-type", f"multipart/form-data; boundary={boundary}".encode()),
            (b"content-length", str(sum(len(c) for c in chunks)).encode()),
            *[(k.lower().encode(), v.encode()) for k, v in caller.headers.items()],
        ]

    viewer, _ = token_caller(world.client, world.who["viewer1"])
    status, pulled = asyncio.run(_asgi_post(world.app, "/api/datasets", headers(viewer), chunks))
    assert status == 403 and pulled == 0, (status, pulled)
    anonymous = Caller(None, None, "none")
    status, pulled = asyncio.run(_asgi_post(world.app, "/api/datasets", headers(anonymous), chunks))
    assert status == 401 and pulled == 0, (status, pulled)
    # the oracle can tell: an engineer's upload is read to its end, then refused as not a table
    engineer, _ = token_caller(world.client, world.who["engineer1"])
    status, pulled = asyncio.run(_asgi_post(world.app, "/api/datasets", headers(engineer), chunks))
    assert status == 422 and pulled == len(chunks), (status, pulled)


# --- 5. audit: creates name the new id; refusals are recorded apart ---------------------------------------
def test_creates_name_the_new_id_and_refusals_are_recorded_apart(world: World) -> None:
    did = world.dataset("engineer1")
    entry = world.audit(action="dataset.create", target=did)
    assert entry["total"] == 1 and entry["items"][0]["actor"] == "engineer1"
    r = world.call("engineer1", "POST", "/api/runs", json={"kind": "bench", "duration_s": 0.2})
    assert world.audit(action="run.create", target=r.json()["id"])["total"] == 1
    before = world.audit(action="dataset.")["total"]
    r = world.call("engineer2", "DELETE", f"/api/datasets/{did}")
    assert r.status_code == 403
    assert world.audit(action="dataset.")["total"] == before  # the state-change entries stay clean
    refused = world.audit(action="refused.dataset.delete", target=did)
    assert refused["total"] == 1
    e = refused["items"][0]
    assert e["actor"] == "engineer2" and e["role"] == "engineer" and e["source"] == "testclient"
    assert e["detail"]["method"] == "DELETE" and e["detail"]["path"] == f"/api/datasets/{did}"
    assert e["detail"]["field"] == "dataset_id" and "engineer1" in e["detail"]["reason"]
    # a viewer's attempt at an engineer's endpoint
    assert world.call("viewer1", "POST", "/api/runs", json={"kind": "bench"}).status_code == 403
    assert world.audit(action="refused.run.create", actor="viewer1")["total"] >= 1


# --- 6. control characters in free text ------------------------------------------------------------------
@pytest.mark.parametrize("bad", ["a\x01b", "\x1b[2J", "x\x7f", "line\nbreak", "tab\there"])
def test_control_characters_in_single_line_text_are_422_naming_the_field(world: World, bad: str) -> None:
    r = world.call("engineer1", "POST", "/api/runs", json={"kind": "bench", "duration_s": 0.2, "label": bad})
    assert r.status_code == 422 and r.json()["error"]["field"] == "label", r.text
    assert "control character" in r.json()["error"]["message"]
    r = world.call("engineer1", "POST", "/api/tokens", json={"name": bad})
    assert r.status_code == 422 and r.json()["error"]["field"] == "name", r.text
    r = world.upload(name=bad)
    assert r.status_code == 422 and r.json()["error"]["field"] == "name", r.text


def test_control_characters_in_notes_are_refused_but_tabs_and_newlines_kept(world: World) -> None:
    rid = world.finished_run()
    did = world.dataset()
    for path in (f"/api/runs/{rid}", f"/api/datasets/{did}"):
        for field in ("label" if "runs" in path else "name", "notes"):
            r = world.call("engineer1", "PATCH", path, json={field: "ok\x00" if field == "notes" else "bell\x07"})
            assert r.status_code == 422 and r.json()["error"]["field"] == field, (path, r.text)
        r = world.call("engineer1", "PATCH", path, json={"notes": "two\nlines\r\n\tindented"})
        assert r.status_code == 200 and r.json()["notes"] == "two\nlines\r\n\tindented"
    r = world.upload(notes="escape \x1b[31m red")
    assert r.status_code == 422 and r.json()["error"]["field"] == "notes"
    step = {"label": "\x08", "dyno_mode": "speed", "setpoint_rpm": 2000, "dwell_s": 1}
    r = world.call("engineer1", "POST", "/api/runs", json={"kind": "sequence", "sequence": [step]})
    assert r.status_code == 422 and r.json()["error"]["field"].endswith("label"), r.text


# --- 7. password change (own) and reset (admin), in REST and the CLI ---------------------------------------
def test_own_password_change_needs_the_current_one_and_ends_other_sessions(world: World) -> None:
    client = world.client
    world.call("admin1", "POST", "/api/users", json={"username": "pwuser", "password": PASSWORD, "role": "viewer"})
    here, elsewhere = login(client, "pwuser", "viewer"), login(client, "pwuser", "viewer")
    token, _ = token_caller(client, here)
    r = here.request(client, "POST", "/api/auth/password", json={"current_password": "not-it-at-all", "new_password": "n" * 12})
    assert r.status_code == 403 and r.json()["error"]["field"] == "current_password"
    r = here.request(client, "POST", "/api/auth/password", json={"current_password": PASSWORD, "new_password": "short"})
    assert r.status_code == 422 and r.json()["error"]["field"] == "new_password"
    new = "a-new-long-password"
    r = here.request(client, "POST", "/api/auth/password", json={"current_password": PASSWORD, "new_password": new})
    assert r.status_code == 204, r.text
    assert here.request(client, "GET", "/api/auth/me").status_code == 200  # the session that changed it stays
    assert elsewhere.request(client, "GET", "/api/auth/me").status_code == 401  # every other one ended
    assert token.request(client, "GET", "/api/auth/me").status_code == 200  # API tokens stay (revoke them apart)
    client.cookies.clear()
    assert client.post("/api/auth/login", json={"username": "pwuser", "password": PASSWORD}).status_code == 401
    client.cookies.clear()
    assert client.post("/api/auth/login", json={"username": "pwuser", "password": new}).status_code == 200
    client.cookies.clear()
    assert world.audit(action="auth.password", actor="pwuser")["total"] == 1
    assert world.audit(action="refused.auth.password", actor="pwuser")["total"] == 1


def test_admin_resets_a_password_and_the_users_sessions_end(world: World) -> None:
    client = world.client
    world.call("admin1", "POST", "/api/users", json={"username": "forgetful", "password": PASSWORD, "role": "engineer"})
    session = login(client, "forgetful", "engineer")
    body = {"new_password": "reset-by-the-admin"}
    assert world.call("engineer1", "PUT", "/api/users/forgetful/password", json=body).status_code == 403
    assert world.call("admin1", "PUT", "/api/users/nobody/password", json=body).status_code == 404
    assert world.call("admin1", "PUT", "/api/users/forgetful/password", json=body).status_code == 204
    assert session.request(client, "GET", "/api/auth/me").status_code == 401
    client.cookies.clear()
    assert client.post("/api/auth/login", json={"username": "forgetful", "password": "reset-by-the-admin"}).status_code == 200
    client.cookies.clear()
    e = world.audit(action="user.reset_password", target="forgetful")
    assert e["total"] == 1 and e["items"][0]["actor"] == "admin1" and "password" not in str(e["items"][0]["detail"])


def test_cli_passwd_resets_a_password(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from server.cli import main

    data = str(tmp_path / "d")
    monkeypatch.setattr(sys, "stdin", io.StringIO("first-password-1\n"))
    assert main(["users", "add", "dana", "--role", "admin", "--password-stdin", "--data-dir", data]) == 0
    monkeypatch.setattr(sys, "stdin", io.StringIO("second-password-2\n"))
    assert main(["users", "passwd", "dana", "--password-stdin", "--data-dir", data]) == 0
    assert "password of dana set" in capsys.readouterr().out
    monkeypatch.setattr(sys, "stdin", io.StringIO("short\n"))
    assert main(["users", "passwd", "dana", "--password-stdin", "--data-dir", data]) == 2
    assert "at least 10 characters" in capsys.readouterr().err
    app = create_app(Settings(data_dir=tmp_path / "d", auth="on"))
    c = TestClient(app)
    assert c.post("/api/auth/login", json={"username": "dana", "password": "first-password-1"}).status_code == 401
    assert c.post("/api/auth/login", json={"username": "dana", "password": "second-password-2"}).status_code == 200


# --- 8. Secure cookies ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("setting", "base_url", "secure"),
    [("auto", "http://testserver", False), ("auto", "https://testserver", True), ("true", "http://testserver", True),
     ("false", "https://testserver", False)],
)  # fmt: skip
def test_session_cookies_are_secure_over_https_or_when_set(tmp_path: Path, setting: str, base_url: str, secure: bool) -> None:
    app = create_app(Settings(data_dir=tmp_path / "d", auth="on", cookie_secure=setting))  # type: ignore[arg-type]
    add_users(app, {"admin1": "admin"})
    c = TestClient(app, base_url=base_url)
    r = c.post("/api/auth/login", json={"username": "admin1", "password": PASSWORD})
    assert r.status_code == 200
    cookies = r.headers.get_list("set-cookie")
    assert len(cookies) == 2
    assert all(("; Secure" in h or "; secure" in h) == secure for h in cookies), cookies


# --- 9. the default host list --------------------------------------------------------------------------------
def test_default_allowed_hosts_are_loopback_only(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ENGINEBENCH_ALLOWED_HOSTS", raising=False)  # the test suite's own setting (tests/conftest.py)
    settings = Settings(data_dir=tmp_path / "d")
    assert sorted(settings.allowed_hosts) == ["127.0.0.1", "::1", "localhost"]
    c = TestClient(create_app(settings))
    r = c.get("/api/runs")  # Host: testserver
    assert r.status_code == 400 and r.json()["error"]["field"] == "Host"
    assert c.get("/api/runs", headers={"Host": "127.0.0.1:8000"}).status_code == 200


# --- 10. the audit action filter takes % and _ literally ------------------------------------------------------
def test_audit_action_filter_takes_percent_and_underscore_literally(world: World) -> None:
    assert world.audit(action="auth.login")["total"] >= len(USERS)
    assert world.audit(action="auth_login")["total"] == 0  # '_' would match the '.'
    assert world.audit(action="%")["total"] == 0
    assert world.audit(action="%login")["total"] == 0
    client = world.client
    client.cookies.clear()
    client.post("/api/auth/login", json={"username": "viewer1", "password": "wrong-password"})
    failed = world.audit(action="auth.login_")
    assert failed["total"] >= 1 and all(e["action"] == "auth.login_failed" for e in failed["items"])


# --- 11. upload errors do not name the server's temp file ------------------------------------------------------
@pytest.mark.parametrize("file_name", ["broken.parquet", "broken.mf4", "broken.csv"])
def test_upload_errors_do_not_leak_the_temp_path(world: World, file_name: str) -> None:
    body = b"PAR1 this is not a parquet file" if file_name.endswith(".parquet") else b"\x00\x01garbage" * 50
    r = world.upload(file_name=file_name, body=body)
    assert r.status_code == 422, r.text
    message = r.json()["error"]["message"]
    data_dir = str(world.app.state.settings.data_dir)
    assert ".upload." not in message and data_dir not in message and "/tmp" not in message, message


# --- quotas: live sessions and stored bytes per user ----------------------------------------------------------
@pytest.fixture(scope="module")
def quota_world(tmp_path_factory: pytest.TempPathFactory) -> Iterator[World]:
    settings = Settings(
        data_dir=tmp_path_factory.mktemp("quota"),
        auth="on",
        max_workers=1,
        warm_up=False,
        live_unattended_stop_s=0.0,
        quota_live_sessions=1,
        quota_stored_bytes=5_000,  # under it before the first 300-row dataset (about 7 kB stored), over it after
        retry_after_s=9,
    )
    app = create_app(settings)
    add_users(app, USERS)
    with TestClient(app) as client:
        yield World(client)


def test_live_sessions_per_user_are_capped_with_retry_after(quota_world: World) -> None:
    w = quota_world
    first = w.call("operator1", "POST", "/api/runs", json={"kind": "live"})
    assert first.status_code == 201, first.text
    r = w.call("operator1", "POST", "/api/runs", json={"kind": "live"})
    assert r.status_code == 429 and r.headers["retry-after"] == "9"
    assert r.json()["error"]["field"] == "quota_live_sessions" and r.json()["error"]["code"] == "quota_exceeded"
    other = w.call("operator2", "POST", "/api/runs", json={"kind": "live"})  # another user's own quota
    assert other.status_code == 201
    for name, resp in (("operator1", first), ("operator2", other)):
        assert w.call(name, "POST", f"/api/runs/{resp.json()['id']}/cancel").status_code == 202
    wait_for(
        lambda: w.call("viewer1", "GET", f"/api/runs/{first.json()['id']}").json()["status"] in TERMINAL,
        timeout_s=30,
        what="the live session to end",
    )
    # its signals count against operator1's stored bytes (this fixture's quota is tiny) until purged
    assert w.call("operator1", "DELETE", f"/api/runs/{first.json()['id']}").status_code == 204
    _purge_all(w)
    again = w.call("operator1", "POST", "/api/runs", json={"kind": "live"})
    assert again.status_code == 201, again.text  # the quota counts running sessions only
    assert w.call("operator1", "POST", f"/api/runs/{again.json()['id']}/cancel").status_code == 202


def test_stored_bytes_per_user_are_capped_with_retry_after(quota_world: World) -> None:
    w = quota_world
    first = w.upload("engineer1")
    assert first.status_code == 201, first.text
    stored = (w.app.state.settings.datasets_dir / f"{first.json()['id']}.npz").stat().st_size
    assert stored > 5_000  # the fixture's premise: one upload carries the user past the quota
    second = w.upload("engineer1")
    assert second.status_code == 429 and second.headers["retry-after"] == "9", second.text
    assert second.json()["error"]["field"] == "quota_stored_bytes"
    r = w.call("engineer1", "POST", "/api/runs", json={"kind": "bench", "duration_s": 0.2})
    assert r.status_code == 429 and r.json()["error"]["field"] == "quota_stored_bytes"
    assert w.upload("engineer2").status_code == 201  # each user has their own
    # a deleted dataset still counts while its file is kept for the retention period; purged, it is freed
    for d in w.call("viewer1", "GET", "/api/datasets", params={"limit": 500}).json()["items"]:
        if d["created_by"] == "engineer1":
            assert w.call("engineer1", "DELETE", f"/api/datasets/{d['id']}").status_code == 204
    again = w.upload("engineer1")
    assert again.status_code == 429  # upload, delete, repeat cannot fill the disk
    # ... and the refusal says so (found in review: it said "delete some first", which did not help)
    message = again.json()["error"]["message"]
    assert f"({stored} of them deleted, kept until the retention period ends or an admin purges them)" in message, message
    _purge_all(w)
    assert w.upload("engineer1").status_code == 201


def _purge_all(w: World) -> None:
    """Purge every deleted run and dataset, as the retention job does once their period is over."""
    from datetime import UTC, datetime, timedelta

    w.app.state.retention.purge(now=datetime.now(UTC) + timedelta(days=10_000))


def test_an_operator_may_end_anothers_live_session_but_not_relabel_or_delete_it(world: World) -> None:
    """The operators' exception to the owner rule covers ending a live session (cancel) only."""
    rid = world.call("admin1", "POST", "/api/runs", json={"kind": "live"}).json()["id"]
    try:
        for method, kw in (("PATCH", {"json": {"label": "renamed by op"}}), ("DELETE", {})):
            r = world.call("operator1", method, f"/api/runs/{rid}", **kw)
            assert r.status_code == 403 and r.json()["error"]["field"] == "run_id", r.text
        assert world.call("viewer1", "GET", f"/api/runs/{rid}").json()["label"] == ""
        assert world.call("operator1", "POST", f"/api/runs/{rid}/cancel").status_code == 202
    finally:
        world.call("admin1", "POST", f"/api/runs/{rid}/cancel")


def test_the_throttle_forgets_keys_whose_attempts_have_left_the_window() -> None:
    """Found in review: a key stayed in memory for the life of the process, one per failing name and address."""
    throttle = Throttle(limit=20, window_s=0.05)
    for i in range(1000):
        assert throttle.take(f"k{i}") == 0
    time.sleep(0.1)  # every attempt has left the window
    assert throttle.take("x") == 0
    assert list(throttle._attempts) == ["x"]
    for _ in range(19):
        throttle.take("x")
    assert throttle.take("x") > 0  # the limit still holds for a live key
