"""Cross-site requests from foreign pages are refused; same-origin and non-browser clients pass."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from server import origin
from server.app import create_app
from server.origin import OriginGuard
from server.settings import Settings

RUN = '{"kind": "bench", "duration_s": 1.0}'


@pytest.fixture
def app_client(tmp_path: Path) -> TestClient:
    """The app without its lifespan: the guard answers before any worker would be needed."""
    settings = Settings(data_dir=tmp_path / "data", allowed_origins=["https://bench.example.com"])
    return TestClient(create_app(settings))


def test_cross_site_simple_post_is_refused_and_stores_nothing(app_client: TestClient) -> None:
    # A foreign page's fetch(..., {mode: "no-cors", body: JSON, "Content-Type": "text/plain"}).
    r = app_client.post("/api/runs", content=RUN, headers={"Origin": "http://evil.example", "Content-Type": "text/plain"})
    assert r.status_code == 403
    err = r.json()["error"]
    assert err["code"] == "forbidden_origin" and err["field"] == "Origin" and "evil.example" in err["message"]
    assert app_client.get("/api/runs").json()["total"] == 0
    for path in ("/api/runs/abc/cancel", "/api/runs/abc/estop", "/api/runs/abc/rerun"):
        assert app_client.post(path, headers={"Origin": "null"}).status_code == 403


def test_same_origin_allowed_origin_and_originless_requests_pass(app_client: TestClient) -> None:
    for headers in ({}, {"Origin": "http://testserver"}, {"Origin": "https://bench.example.com"}):
        assert app_client.post("/api/runs/abc/cancel", headers=headers).status_code == 404  # reached the route
    # Reads are never refused: a foreign Origin on GET only affects what the browser lets the page see.
    assert app_client.get("/api/runs", headers={"Origin": "http://evil.example"}).status_code == 200


def test_cross_site_websocket_is_refused_before_accept(app_client: TestClient) -> None:
    with (
        pytest.raises(WebSocketDisconnect) as exc,
        app_client.websocket_connect("/api/runs/abc/stream", headers={"Origin": "http://evil.example"}),
    ):
        pass
    assert exc.value.code == 1008


@pytest.mark.parametrize(
    ("origin", "host", "passes"),
    [
        ("http://127.0.0.1:8000", "127.0.0.1:8000", True),
        ("http://localhost:8000", "127.0.0.1:8000", False),  # another name is another origin
        ("http://127.0.0.1:8001", "127.0.0.1:8000", False),
        ("http://EXAMPLE.com", "example.com", True),  # default port, case-insensitive host
        ("https://example.com", "example.com:443", True),  # host and port compared: a TLS proxy forwards http
        ("file://", "127.0.0.1:8000", False),
    ],
)
def test_origin_matching_rules(origin: str, host: str, passes: bool) -> None:
    guard = OriginGuard(app=None)  # type: ignore[arg-type]
    scope = {
        "type": "http",
        "method": "POST",
        "scheme": "http",
        "headers": [(b"origin", origin.encode()), (b"host", host.encode())],
    }
    assert (guard.refused(scope) is None) is passes


def _refusal_rows(client: TestClient) -> list[dict[str, object]]:
    items: list[dict[str, object]] = client.get("/api/audit", params={"action": "refused.origin", "limit": 500}).json()["items"]
    return items


def test_a_cross_origin_refusal_is_audited(app_client: TestClient) -> None:
    evil = {"Origin": "http://evil.example\u202e".encode()}  # the caller's bytes (U+202E, bidi override): stored escaped
    assert app_client.post("/api/runs", content=RUN, headers={**evil, "Content-Type": "application/json"}).status_code == 403
    with pytest.raises(WebSocketDisconnect), app_client.websocket_connect("/api/runs/abc/stream", headers=evil):
        pass
    ws, post = _refusal_rows(app_client)  # newest first
    assert post["actor"] == "-" and post["source"] == "testclient" and post["target"] == "/api/runs"
    detail = post["detail"]
    assert isinstance(detail, dict)
    assert detail["method"] == "POST" and detail["field"] == "Origin"
    assert detail["origin"] == "'http://evil.example\\xe2\\x80\\xae'"
    assert "is not this server" in str(detail["reason"])
    assert ws["target"] == "/api/runs/abc/stream" and ws["detail"]["method"] == "WEBSOCKET"  # type: ignore[index]
    # a request that passed the guard writes no such row
    assert app_client.post("/api/runs/abc/cancel", headers={"Origin": "http://testserver"}).status_code == 404
    assert len(_refusal_rows(app_client)) == 2
    # the caller's path is stored escaped too (found in review: NUL, ESC and CR/LF reached the log and its CSV raw)
    assert app_client.post("/api/%1b%5b31m%00%0d%0aX", headers={"Origin": "http://evil.example"}).status_code == 403
    row = _refusal_rows(app_client)[0]
    assert row["target"] == "/api/\\x1b[31m\\x00\\r\\nX" and row["detail"]["path"] == row["target"], row  # type: ignore[index]


def test_audited_cross_origin_refusals_are_bounded_per_address_and_in_total(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """Anyone can send a foreign Origin without credentials: every refusal is a 403, but only the first
    few per address (and in all) in a window write a row, so a flood cannot fill the audit table."""
    monkeypatch.setattr(origin, "AUDITED_PER_ADDRESS", 3)
    monkeypatch.setattr(origin, "AUDITED_TOTAL", 5)
    app = create_app(Settings(data_dir=tmp_path / "data"))
    reader = TestClient(app)
    for address, refusals in (("192.0.2.1", 6), ("192.0.2.2", 6), ("192.0.2.3", 1)):
        caller = TestClient(app, client=(address, 40000))
        for _ in range(refusals):
            assert caller.post("/api/runs/abc/cancel", headers={"Origin": "http://evil.example"}).status_code == 403
    rows = _refusal_rows(reader)
    assert sorted(str(r["source"]) for r in rows) == ["192.0.2.1"] * 3 + ["192.0.2.2"] * 2
    # the 8 past the budget left a trace: a warning at the first, then at most one per window
    warned = [r.getMessage() for r in caplog.records if "past the audit budget" in r.getMessage()]
    assert warned == [
        "1 cross-origin refusal(s) past the audit budget (3 per address, 5 in all per 300 s) were not audited; "
        "the latest from 192.0.2.1"
    ], warned
