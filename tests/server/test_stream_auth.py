"""An open stream outlives no credential: revoking its token, logging out or removing its user closes it.

The bound is ``stream_auth_check_s`` (0.5 s here) plus one frame period; the test allows 2 s of
slack on top for a loaded machine (the claim checked is "closed within the bound", not a speed).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from server.app import create_app
from server.settings import Settings
from tests.server.auth_helpers import PASSWORD, Caller, add_users, login, token_caller

CHECK_S = 0.5
SLACK_S = 2.0


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[TestClient, dict[str, Caller], str]]:
    settings = Settings(
        data_dir=tmp_path_factory.mktemp("stream-auth"),
        auth="on",
        max_workers=1,
        warm_up=False,
        live_unattended_stop_s=0.0,
        stream_auth_check_s=CHECK_S,
    )
    app = create_app(settings)
    add_users(app, {"admin1": "admin", "operator1": "operator"})
    with TestClient(app) as client:
        callers = {name: login(client, name, role) for name, role in (("admin1", "admin"), ("operator1", "operator"))}
        r = callers["operator1"].request(client, "POST", "/api/runs", json={"kind": "live"})
        assert r.status_code == 201, r.text
        rid = r.json()["id"]
        yield client, callers, rid
        callers["operator1"].request(client, "POST", f"/api/runs/{rid}/cancel")


def _watch_until_closed(client: TestClient, rid: str, caller: Caller, revoke: Callable[[], Any]) -> tuple[float, dict[str, Any]]:
    """Open the stream, see frames, call ``revoke``; returns (seconds until the error message, that message)."""
    with client.websocket_connect(f"/api/runs/{rid}/stream?channels=speed_rpm", headers=caller.ws_headers()) as ws:
        assert ws.receive_json()["type"] == "hello"
        assert ws.receive_json()["type"] in ("frame", "event")  # the stream is live
        revoke()
        t0 = time.monotonic()
        while True:
            msg = ws.receive_json()
            elapsed = time.monotonic() - t0
            assert msg["type"] != "end", "the session ended before the stream was closed"
            if msg["type"] == "error":
                with pytest.raises(WebSocketDisconnect) as exc:
                    ws.receive_json()
                assert exc.value.code == 4401
                return elapsed, msg
            assert elapsed < CHECK_S + SLACK_S, f"still streaming {elapsed:.1f} s after the revocation"


def test_revoking_the_streams_token_closes_it(world: tuple[TestClient, dict[str, Caller], str]) -> None:
    client, callers, rid = world
    tok, token_id = token_caller(client, callers["operator1"], role="viewer")
    elapsed, msg = _watch_until_closed(
        client, rid, tok, lambda: callers["operator1"].request(client, "DELETE", f"/api/tokens/{token_id}")
    )
    assert elapsed < CHECK_S + SLACK_S and msg["error"]["field"] == "Authorization" and "revoked" in msg["error"]["message"]


def test_logging_out_closes_the_sessions_stream(world: tuple[TestClient, dict[str, Caller], str]) -> None:
    client, _, rid = world
    session = login(client, "operator1", "operator")
    elapsed, msg = _watch_until_closed(client, rid, session, lambda: session.request(client, "POST", "/api/auth/logout"))
    assert elapsed < CHECK_S + SLACK_S and msg["error"]["field"] == "session"


def test_removing_the_user_closes_their_streams(world: tuple[TestClient, dict[str, Caller], str]) -> None:
    client, callers, rid = world
    admin = callers["admin1"]
    assert admin.request(client, "POST", "/api/users", json={"username": "leaver", "password": PASSWORD, "role": "viewer"})
    session = login(client, "leaver", "viewer")
    elapsed, msg = _watch_until_closed(client, rid, session, lambda: admin.request(client, "DELETE", "/api/users/leaver"))
    assert elapsed < CHECK_S + SLACK_S and msg["error"]["status"] == 401


def test_an_admin_password_reset_revokes_the_users_tokens_and_closes_their_streams(
    world: tuple[TestClient, dict[str, Caller], str],
) -> None:
    client, callers, rid = world
    admin = callers["admin1"]
    body = {"username": "compromised", "password": PASSWORD, "role": "viewer"}
    assert admin.request(client, "POST", "/api/users", json=body).status_code == 201
    session = login(client, "compromised", "viewer")
    tok, token_id = token_caller(client, session)
    second, _ = token_caller(client, session)
    assert tok.request(client, "GET", "/api/auth/me").status_code == 200
    reset = {"new_password": "reset-after-a-leak"}
    elapsed, msg = _watch_until_closed(
        client, rid, tok, lambda: admin.request(client, "PUT", "/api/users/compromised/password", json=reset)
    )
    assert elapsed < CHECK_S + SLACK_S and msg["error"]["field"] == "Authorization"
    # every token and the session fail at once, not only the one that streamed
    for caller in (tok, second, session):
        assert caller.request(client, "GET", "/api/auth/me").status_code == 401
    tokens = admin.request(client, "GET", "/api/tokens", params={"all": "true"}).json()
    mine = [t for t in tokens if t["username"] == "compromised"]
    assert len(mine) == 2 and all(t["revoked_at"] for t in mine) and token_id in {t["id"] for t in mine}
    entry = admin.request(client, "GET", "/api/audit", params={"action": "user.reset_password", "target": "compromised"})
    detail = entry.json()["items"][0]["detail"]
    assert detail == {"sessions_ended": 1, "tokens_revoked": 2}


def test_a_stream_whose_credentials_stay_valid_keeps_running(world: tuple[TestClient, dict[str, Caller], str]) -> None:
    client, callers, rid = world
    with client.websocket_connect(f"/api/runs/{rid}/stream?channels=speed_rpm", headers=callers["admin1"].ws_headers()) as ws:
        assert ws.receive_json()["type"] == "hello"
        t0, frames = time.monotonic(), 0
        while time.monotonic() - t0 < 4 * CHECK_S:  # several checks pass
            msg = ws.receive_json()
            assert msg["type"] in ("frame", "event"), msg
            frames += msg["type"] == "frame"
        assert frames >= 10
