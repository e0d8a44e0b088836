"""Hardening: Host allowlist (DNS rebinding), JSON-only bodies, security headers, 405, NUL in queries, Retry-After.

In-process app without its lifespan (no workers): every check here answers before a job would run.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from server.app import create_app
from server.hardening import host_name
from server.settings import Settings

RUN = '{"kind": "bench", "duration_s": 1.0}'


@pytest.fixture(scope="module")
def app_client(tmp_path_factory: pytest.TempPathFactory) -> TestClient:
    """One app for the module: nothing here stores anything (each test checks that)."""
    return TestClient(create_app(Settings(data_dir=tmp_path_factory.mktemp("data"))))


def test_dns_rebinding_host_is_refused_on_rest_and_websocket(app_client: TestClient) -> None:
    # The rebinding page's requests carry the attacker's name in both Host and Origin: the Origin check alone passed them.
    evil = {"Host": "evil.example:8000", "Origin": "http://evil.example:8000"}
    for method, path in (("POST", "/api/runs"), ("DELETE", "/api/runs/abc"), ("GET", "/api/runs"), ("GET", "/")):
        r = app_client.request(method, path, headers={**evil, "Content-Type": "application/json"}, content=RUN)
        assert r.status_code == 400, (method, path)
        err = r.json()["error"]
        assert err["code"] == "invalid_host" and err["field"] == "Host" and "evil.example" in err["message"]
    with pytest.raises(WebSocketDisconnect) as exc, app_client.websocket_connect("/api/runs/abc/stream", headers=evil):
        pass
    assert exc.value.code == 1008
    assert app_client.get("/api/runs").json()["total"] == 0
    # loopback names (with or without port, IPv6 in brackets) are served
    for host in ("127.0.0.1:8000", "localhost", "[::1]:8000"):
        assert app_client.get("/api/runs", headers={"Host": host}).status_code == 200, host


@pytest.mark.parametrize(
    ("header", "name"), [("Example.COM:80", "example.com"), ("[::1]:8000", "::1"), ("::1", "::1"), ("127.0.0.1", "127.0.0.1")]
)
def test_host_name_parsing(header: str, name: str) -> None:
    assert host_name(header) == name


def test_allowed_hosts_setting_extends_the_list(tmp_path: Path) -> None:
    c = TestClient(create_app(Settings(data_dir=tmp_path / "d", allowed_hosts=["bench.lab"])))
    assert c.get("/api/runs", headers={"Host": "bench.lab:8000"}).status_code == 200
    assert c.get("/api/runs", headers={"Host": "127.0.0.1"}).status_code == 400


@pytest.mark.parametrize(
    "ctype", ["text/plain", "application/x-www-form-urlencoded", "multipart/form-data; boundary=x", "application/xml", None]
)
def test_json_endpoints_accept_only_json(app_client: TestClient, ctype: str | None) -> None:
    headers = {"Content-Type": ctype} if ctype else {}
    r = app_client.post("/api/runs", content=RUN, headers=headers)
    assert r.status_code == 415
    assert r.json()["error"]["code"] == "unsupported_media_type" and r.json()["error"]["field"] == "Content-Type"
    # a typed but empty cross-site form post to a bodyless endpoint is refused as well
    assert app_client.post("/api/runs/abc/estop", headers={"Content-Type": "text/plain"}).status_code == 415 if ctype else True
    assert app_client.get("/api/runs").json()["total"] == 0


def test_json_with_charset_and_bodyless_posts_pass(app_client: TestClient) -> None:
    r = app_client.post("/api/runs/abc/cancel")  # no body, no type: reaches the route
    assert r.status_code == 404
    r = app_client.post("/api/runs", content="{}", headers={"Content-Type": "application/json; charset=utf-8"})
    assert r.status_code == 422  # reached the config parser


PAGES = [
    "/",
    "/index.html",
    "/js/app.js",
    "/style.css",
    "/docs",
    "/openapi.json",
    "/api/runs",
    "/api/health",
    "/api/runs/nope",
    "/favicon.ico",
    "/no-such-page",
]


@pytest.mark.parametrize("path", PAGES)
def test_security_headers_on_every_page(app_client: TestClient, path: str) -> None:
    r = app_client.get(path)
    csp = r.headers["content-security-policy"]
    assert "frame-ancestors 'none'" in csp and "default-src 'self'" in csp and "object-src 'none'" in csp
    assert ("'unsafe-inline'" in csp.split("script-src")[1].split(";")[0]) == path.startswith("/docs")
    assert r.headers["x-content-type-options"] == "nosniff"
    assert r.headers["x-frame-options"] == "DENY"
    assert r.headers["referrer-policy"] == "no-referrer"


def test_error_responses_of_the_guards_carry_the_headers_too(app_client: TestClient) -> None:
    r = app_client.get("/api/runs", headers={"Host": "evil.example"})
    assert r.status_code == 400 and "frame-ancestors 'none'" in r.headers["content-security-policy"]


@pytest.mark.parametrize("value", ["\x00", "a\x00b", "\x1f", "\x7f", "x\x08"])
@pytest.mark.parametrize("param", ["q", "kind", "label"])
def test_control_characters_in_query_values_are_422(app_client: TestClient, value: str, param: str) -> None:
    r = app_client.get("/api/runs", params={param: value})
    assert r.status_code == 422
    err = r.json()["error"]
    assert err["field"] == param and "control characters" in err["message"]


def test_tabs_and_unicode_in_queries_are_fine(app_client: TestClient) -> None:
    assert app_client.get("/api/runs", params={"q": "Drehmoment\tµ"}).status_code == 200


@pytest.mark.parametrize(
    ("method", "path", "allow"),
    [
        ("GET", "/api/runs/abc/cancel", "POST"),
        ("PUT", "/api/runs", "GET, POST"),
        ("GET", "/api/runs/abc/estop", "POST"),
        ("POST", "/api/models", "GET"),
        ("PUT", "/api/runs/abc/lease", "DELETE, POST"),
    ],
)
def test_wrong_method_on_an_api_path_is_405_with_allow(app_client: TestClient, method: str, path: str, allow: str) -> None:
    r = app_client.request(method, path, headers={"Content-Type": "application/json"})
    assert r.status_code == 405
    assert r.headers["allow"] == allow
    assert r.json()["error"]["code"] == "method_not_allowed"


def test_unknown_api_path_is_404(app_client: TestClient) -> None:
    r = app_client.get("/api/nothing/here")
    assert r.status_code == 404 and r.json()["error"]["code"] == "not_found"


def test_queue_full_503_has_retry_after(tmp_path: Path) -> None:
    settings = Settings(
        data_dir=tmp_path / "d", max_workers=1, warm_up=False, max_queued_jobs=1, retry_after_s=7, job_max_realtime_factor=1.0
    )
    with TestClient(create_app(settings)) as c:
        first = c.post("/api/runs", json={"kind": "bench", "duration_s": 30.0})
        assert first.status_code == 201
        r = c.post("/api/runs", json={"kind": "bench", "duration_s": 1.0})
        assert r.status_code == 503 and r.headers["retry-after"] == "7"
        assert c.post(f"/api/runs/{first.json()['id']}/cancel").status_code == 202


def test_signals_are_capped_and_parquet_streams_in_row_groups(tmp_path: Path) -> None:
    import io

    import pyarrow.parquet as pq

    from tests.server.conftest import wait_terminal

    # 70 s at 1 kHz = 70 000 samples; asking for 1e6 points returns at most signals_max_points (min/max pairs)
    settings = Settings(data_dir=tmp_path / "d", max_workers=1, warm_up=False, signals_max_points=500)
    with TestClient(create_app(settings)) as c:
        rid = c.post("/api/runs", json={"kind": "bench", "duration_s": 70.0}).json()["id"]
        assert wait_terminal(c, rid, timeout_s=60)["status"] == "succeeded"
        body = c.get(f"/api/runs/{rid}/signals", params={"max_points": 1_000_000, "channels": "speed_rpm"}).json()
        assert body["n_samples"] == 70_000 and body["decimated"] and len(body["t"]) <= 500
        # the Parquet export is written and sent one 65 536-sample row group at a time
        r = c.get(f"/api/runs/{rid}/export.parquet")
        assert r.status_code == 200 and "content-length" not in r.headers  # streamed (chunked), not built whole
        f = pq.ParquetFile(io.BytesIO(r.content))
        assert f.metadata.num_rows == 70_000 and f.metadata.num_row_groups == 2
        table = f.read(columns=["time_s"])
        assert table.column("time_s")[69_999].as_py() == pytest.approx(69.999, abs=1e-9)
        assert f.schema_arrow.field("speed_rpm").metadata == {b"unit": b"rpm"}
