"""Role x endpoint matrix over every route of the app, REST and WebSocket, with a session cookie and a token.

The oracle is the access policy below (``POLICY``: the lowest role of each endpoint, written
from the issue's role definitions).  Routes are enumerated from the app itself, so a route
someone adds later without declaring a permission fails :func:`test_every_route_declares_a_permission`,
and one that declares a permission is put through the matrix automatically.  A cell passes when
an anonymous caller gets 401, a caller below the role 403, and a caller at or above it anything
but 401/403 (path ids do not exist, bodies are empty: 404 and 422 are "allowed through").
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from server.app import create_app
from server.permissions import iter_routes
from server.principal import ROLE_RANK
from server.settings import Settings
from tests.server.auth_helpers import ROLES, Caller, add_users, login, token_caller

#: The access policy: lowest role per (method, path); None = public.
POLICY: dict[tuple[str, str], str | None] = {
    ("GET", "/api/health"): None,
    ("GET", "/api/meta"): "viewer",
    ("POST", "/api/runs"): "engineer",
    ("GET", "/api/runs"): "viewer",
    ("GET", "/api/runs/{run_id}"): "viewer",
    ("PATCH", "/api/runs/{run_id}"): "engineer",
    ("DELETE", "/api/runs/{run_id}"): "engineer",
    ("POST", "/api/runs/{run_id}/cancel"): "engineer",
    ("POST", "/api/runs/{run_id}/rerun"): "engineer",
    ("GET", "/api/runs/{run_id}/signals"): "viewer",
    ("GET", "/api/runs/{run_id}/export.csv"): "viewer",
    ("GET", "/api/runs/{run_id}/export.parquet"): "viewer",
    ("GET", "/api/runs/{run_id}/points.csv"): "viewer",
    ("GET", "/api/runs/{run_id}/points.parquet"): "viewer",
    ("POST", "/api/runs/{run_id}/lease"): "operator",
    ("DELETE", "/api/runs/{run_id}/lease"): "operator",
    ("POST", "/api/runs/{run_id}/commands"): "operator",
    ("POST", "/api/runs/{run_id}/stop"): "operator",
    ("POST", "/api/runs/{run_id}/estop"): "operator",
    ("GET", "/api/models"): "viewer",
    ("GET", "/api/models/{model_id}"): "viewer",
    ("WS", "/api/runs/{run_id}/stream"): "viewer",
    ("GET", "/favicon.ico"): None,
    ("GET", "/vendor/plotly-{version}.min.js"): None,
    ("POST", "/api/auth/login"): None,
    ("POST", "/api/auth/logout"): "viewer",
    ("GET", "/api/auth/me"): "viewer",
    ("GET", "/api/tokens"): "viewer",
    ("POST", "/api/tokens"): "viewer",
    ("GET", "/api/tokens/{token_id}"): "viewer",
    ("DELETE", "/api/tokens/{token_id}"): "viewer",
    ("GET", "/api/users"): "admin",
    ("GET", "/api/users/{username}"): "admin",
    ("POST", "/api/users"): "admin",
    ("PATCH", "/api/users/{username}"): "admin",
    ("DELETE", "/api/users/{username}"): "admin",
    ("GET", "/api/audit"): "admin",
    ("GET", "/api/audit.csv"): "admin",
    ("GET", "/api/admin/deleted-runs"): "admin",
    ("POST", "/api/runs/{run_id}/restore"): "admin",
    ("GET", "/api/admin/retention"): "admin",
    ("PUT", "/api/admin/retention"): "admin",
    ("GET", "/api/admin/deleted-datasets"): "admin",
    ("POST", "/api/datasets/{dataset_id}/restore"): "admin",
    ("POST", "/api/auth/password"): "viewer",
    ("PUT", "/api/users/{username}/password"): "admin",
    ("POST", "/api/datasets"): "engineer",
    ("PATCH", "/api/datasets/{dataset_id}"): "engineer",
    ("DELETE", "/api/datasets/{dataset_id}"): "engineer",
    ("POST", "/api/preview"): "viewer",
    ("POST", "/api/tuner"): "viewer",
}
#: FastAPI's own documentation routes: public, no dependency of ours.
FRAMEWORK = {"/openapi.json", "/docs", "/docs/oauth2-redirect"}
UNSAFE = {"POST", "PUT", "PATCH", "DELETE"}


def endpoints(app: object) -> list[tuple[str, str, object]]:
    out = []
    for r in iter_routes(app):
        if r.path in FRAMEWORK or r.name == "api_method_fallback":
            continue
        for method in ["WS"] if r.websocket else sorted(r.methods - {"HEAD"}):
            out.append((method, r.path, r.permission))
    return out


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[TestClient, dict[str, list[Caller]]]]:
    settings = Settings(data_dir=tmp_path_factory.mktemp("auth"), auth="on", max_workers=1, warm_up=False)
    app = create_app(settings)
    add_users(app, {f"{role}1": role for role in ROLES})
    with TestClient(app) as client:
        callers: dict[str, list[Caller]] = {"anonymous": [Caller(None, None, "none")]}
        for role in ROLES:
            session = login(client, f"{role}1", role)
            callers[role] = [session, token_caller(client, session)[0]]
        yield client, callers


def test_every_route_declares_a_permission_and_state_changes_an_audit_action(tmp_path: Path) -> None:
    app = create_app(Settings(data_dir=tmp_path / "d"))
    found = endpoints(app)
    undeclared = [(m, p) for m, p, perm in found if perm is None]
    assert not undeclared, f"routes without require(...) or public(): {undeclared}"
    unaudited = [
        (m, p)
        for m, p, perm in found  # type: ignore[attr-defined]
        if m in UNSAFE and perm.role is not None and not perm.audit and not perm.reads_only
    ]  # type: ignore[attr-defined]
    assert not unaudited, f"state-changing routes without an audit action: {unaudited}"
    for method, path, perm in found:
        if (method, path) in POLICY:
            assert perm.role == POLICY[(method, path)], (method, path)  # type: ignore[attr-defined]
    missing = set(POLICY) - {(m, p) for m, p, _ in found}
    assert not missing, f"policy lists endpoints the app does not have: {missing}"


def _concrete(path: str) -> str:
    return re.sub(r"\{[^}]+\}", "nope", path)


def _expected(required: str | None, caller: Caller) -> int | None:
    """401 / 403, or None for 'allowed through'."""
    if required is None:
        return None
    if caller.role is None:
        return 401
    return 403 if ROLE_RANK[caller.role] < ROLE_RANK[required] else None


def test_rest_matrix_every_cell(world: tuple[TestClient, dict[str, list[Caller]]]) -> None:
    client, callers = world
    spec = client.get("/openapi.json").json()["paths"]
    cells = 0
    for method, path, perm in endpoints(client.app):
        if method == "WS" or path == "/api/auth/logout":
            continue
        required = perm.role  # type: ignore[attr-defined]
        for who, ways in callers.items():
            for caller in ways:
                kw = {"json": {}} if method in ("POST", "PUT", "PATCH") else {}
                r = caller.request(client, method, _concrete(path), **kw)
                want = _expected(required, caller)
                where = f"{method} {path} as {who} via {caller.via}: {r.status_code} {r.text[:200]}"
                if want is None:
                    assert r.status_code not in (401, 403), where
                else:
                    assert r.status_code == want, where
                    assert r.json()["error"]["code"] in ("unauthenticated", "forbidden"), where
                if r.status_code in (401, 403, 429) and path in spec:  # a refusal the route gives is in its OpenAPI entry
                    documented = spec[path][method.lower()]["responses"].get(str(r.status_code), {})
                    assert documented.get("content", {}).get("application/json", {}).get("schema") == {
                        "$ref": "#/components/schemas/ErrorResponse"
                    }, f"{where}: not documented"
                cells += 1
    assert cells >= 35 * 9


def test_websocket_matrix_every_cell(world: tuple[TestClient, dict[str, list[Caller]]]) -> None:
    client, callers = world
    for who, ways in callers.items():
        for caller in ways:
            with (
                pytest.raises(WebSocketDisconnect) as exc,
                client.websocket_connect("/api/runs/nope/stream", headers=caller.ws_headers()) as ws,
            ):
                # allowed through: the stream's own 404 for an unknown run; refused: the 401, as the REST body
                status = 401 if who == "anonymous" else 404
                msg = ws.receive_json()
                assert msg["type"] == "error" and msg["error"]["status"] == status, (who, caller.via, msg)
                ws.receive_json()
            assert exc.value.code == 4000 + status, (who, caller.via)


def test_revoked_token_fails_at_once_and_tokens_never_exceed_their_owner(
    world: tuple[TestClient, dict[str, list[Caller]]],
) -> None:
    client, callers = world
    engineer = callers["engineer"][0]
    tok, token_id = token_caller(client, engineer)
    assert tok.request(client, "GET", "/api/runs").status_code == 200
    assert engineer.request(client, "DELETE", f"/api/tokens/{token_id}").status_code == 200
    r = tok.request(client, "GET", "/api/runs")
    assert r.status_code == 401 and r.json()["error"]["field"] == "Authorization"
    # a token cannot be minted above its owner; a lower one acts with the lower role
    r = engineer.request(client, "POST", "/api/tokens", json={"role": "admin"})
    assert r.status_code == 403 and r.json()["error"]["field"] == "role"
    low, _ = token_caller(client, engineer, role="viewer")
    assert low.request(client, "POST", "/api/runs", json={}).status_code == 403
    # the listing never shows a secret
    listed = engineer.request(client, "GET", "/api/tokens").json()
    assert listed and all("token" not in t for t in listed)


def test_login_cookie_flags_csrf_and_throttle(world: tuple[TestClient, dict[str, list[Caller]]]) -> None:
    client, callers = world
    client.cookies.clear()
    r = client.post("/api/auth/login", json={"username": "viewer1", "password": "correct-horse-42"})
    cookies = r.headers.get_list("set-cookie")
    session_cookie = next(c for c in cookies if c.startswith("eb_session="))
    assert "HttpOnly" in session_cookie and "SameSite=strict" in session_cookie
    client.cookies.clear()
    engineer = callers["engineer"][0]
    # the session cookie alone does not change state: the CSRF token header is required
    no_csrf = Caller(engineer.username, engineer.role, "cookie", {}, engineer.cookies)
    r = no_csrf.request(client, "POST", "/api/runs", json={"kind": "bench", "duration_s": 0.1})
    assert r.status_code == 403 and r.json()["error"]["field"] == "X-CSRF-Token"
    wrong = Caller(engineer.username, engineer.role, "cookie", {"X-CSRF-Token": "guess"}, engineer.cookies)
    assert wrong.request(client, "POST", "/api/runs", json={}).status_code == 403
    # a cross-site form post and a text/plain post with the cookie are refused before any route runs
    form = no_csrf.request(
        client,
        "POST",
        "/api/runs",
        content="kind=bench",
        headers={"Content-Type": "application/x-www-form-urlencoded", "Origin": "http://evil.example"},
    )
    assert form.status_code == 403
    plain = engineer.request(client, "POST", "/api/runs", content='{"kind": "bench"}', headers={"Content-Type": "text/plain"})
    assert plain.status_code == 415
    # throttled: after 5 wrong passwords even the right one waits
    for _ in range(5):
        assert client.post("/api/auth/login", json={"username": "operator1", "password": "wrong-password"}).status_code == 401
    r = client.post("/api/auth/login", json={"username": "operator1", "password": "correct-horse-42"})
    assert r.status_code == 429 and int(r.headers["retry-after"]) > 0
    client.cookies.clear()


def test_a_new_token_and_a_new_user_answer_location_and_can_be_read_there(
    world: tuple[TestClient, dict[str, list[Caller]]],
) -> None:
    client, callers = world
    engineer, viewer, admin = callers["engineer"][0], callers["viewer"][0], callers["admin"][0]
    r = engineer.request(client, "POST", "/api/tokens", json={"name": "located"})
    assert r.status_code == 201, r.text
    created = r.json()
    assert r.headers["Location"] == created["url"] == f"/api/tokens/{created['id']}"
    own = engineer.request(client, "GET", r.headers["Location"])
    assert own.status_code == 200 and own.json() == {k: v for k, v in created.items() if k != "token"}, own.text
    assert admin.request(client, "GET", r.headers["Location"]).json()["username"] == "engineer1"  # an admin reads anyone's
    # another user's token is as missing as a token that does not exist
    for caller, path in ((viewer, r.headers["Location"]), (engineer, "/api/tokens/nope")):
        refused = caller.request(client, "GET", path)
        assert refused.status_code == 404 and refused.json()["error"]["field"] == "id", refused.text
    assert Caller(None, None, "none").request(client, "GET", r.headers["Location"]).status_code == 401
    r = admin.request(
        client, "POST", "/api/users", json={"username": "located1", "password": "correct-horse-42", "role": "viewer"}
    )
    assert r.status_code == 201, r.text
    assert r.headers["Location"] == r.json()["url"] == "/api/users/located1"
    got = admin.request(client, "GET", r.headers["Location"])
    assert got.status_code == 200 and got.json() == r.json(), got.text
    assert engineer.request(client, "GET", r.headers["Location"]).status_code == 403
    missing = admin.request(client, "GET", "/api/users/nobody")
    assert missing.status_code == 404 and missing.json()["error"]["field"] == "username"
