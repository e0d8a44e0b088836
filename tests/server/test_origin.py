"""Cross-site requests from foreign pages are refused; same-origin and non-browser clients pass."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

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
