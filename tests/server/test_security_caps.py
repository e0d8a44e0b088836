"""Resource caps: WebSocket streams per user and in total, connections with unfinished headers.

The header limits live in the uvicorn protocol that ``enginebench serve`` installs, so that test
runs the real CLI in a subprocess.  Each test checks behaviour (refused, closed, still serving);
``bench/bench_server.py`` prints the latency figures.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from server.app import create_app
from server.settings import Settings
from server.testing import free_port
from tests.server.auth_helpers import add_users, login


@pytest.fixture(scope="module")
def capped(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    settings = Settings(
        data_dir=tmp_path_factory.mktemp("caps"),
        auth="on",
        max_workers=1,
        warm_up=False,
        ws_max_connections=3,
        ws_max_user_connections=2,
        live_unattended_stop_s=0.0,
    )
    app = create_app(settings)
    add_users(app, {"admin1": "admin", "op1": "operator", "op2": "operator"})
    with TestClient(app) as c:
        yield c


def refused_stream(client: TestClient, url: str, headers: dict[str, str]) -> str:
    """Open a stream that is over a cap: its ``error`` message (429), then close 4429; returns the close reason."""
    with pytest.raises(WebSocketDisconnect) as exc, client.websocket_connect(url, headers=headers) as ws:
        msg = ws.receive_json()
        assert msg["type"] == "error" and msg["error"]["status"] == 429, msg
        ws.receive_json()
    assert exc.value.code == 4429 and exc.value.reason == msg["error"]["message"][:123]
    return exc.value.reason


def test_websocket_streams_are_capped_per_user_and_in_total(capped: TestClient) -> None:
    op1, op2 = login(capped, "op1", "operator"), login(capped, "op2", "operator")
    rid = op1.request(capped, "POST", "/api/runs", json={"kind": "live"}).json()["id"]
    url = f"/api/runs/{rid}/stream"
    with ExitStack() as stack:
        for _ in range(2):
            ws = stack.enter_context(capped.websocket_connect(url, headers=op1.ws_headers()))
            assert ws.receive_json()["type"] == "hello"
        assert "ws_max_user_connections" in refused_stream(capped, url, op1.ws_headers())
        ws = stack.enter_context(capped.websocket_connect(url, headers=op2.ws_headers()))
        assert ws.receive_json()["type"] == "hello"
        assert "ws_max_connections" in refused_stream(capped, url, op2.ws_headers())
        assert capped.app.state.stream_slots.open_count() == 3  # type: ignore[attr-defined]
    # closed sockets give their slots back
    deadline = time.monotonic() + 5
    while capped.app.state.stream_slots.open_count() and time.monotonic() < deadline:  # type: ignore[attr-defined]
        time.sleep(0.05)
    with capped.websocket_connect(url, headers=op1.ws_headers()) as ws:
        assert ws.receive_json()["type"] == "hello"
    assert op1.request(capped, "POST", f"/api/runs/{rid}/estop").status_code == 202


@contextlib.contextmanager
def _served(tmp_path: Path, settings: dict[str, str]) -> Iterator[tuple[str, int]]:
    """``enginebench serve`` (the real CLI, its uvicorn options included) on a free port; yields (base URL, port)."""
    port = free_port()
    env = {**os.environ, "ENGINEBENCH_WARM_UP": "false", "ENGINEBENCH_MAX_WORKERS": "1", **settings}
    log = (tmp_path / "serve.log").open("wb")
    proc = subprocess.Popen(
        [sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--data-dir", str(tmp_path)],
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(f"{base}/api/health", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert time.monotonic() < deadline and proc.poll() is None, (tmp_path / "serve.log").read_text()
            time.sleep(0.2)
        yield base, port
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, 15)
        proc.wait(timeout=20)
        log.close()


def test_connections_with_unfinished_headers_are_capped_and_timed_out(tmp_path: Path) -> None:
    socks: list[socket.socket] = []
    with _served(tmp_path, {"ENGINEBENCH_MAX_INCOMPLETE_CONNECTIONS": "5", "ENGINEBENCH_HEADER_TIMEOUT_S": "1.0"}) as (
        base,
        port,
    ):
        try:
            for _ in range(8):  # slowloris: a request line and one header, never the blank line
                s = socket.create_connection(("127.0.0.1", port))
                s.sendall(b"GET /api/runs HTTP/1.1\r\nHost: 127.0.0.1\r\n")
                s.setblocking(False)  # the checks below must not wait (the header timeout keeps running)
                socks.append(s)
            time.sleep(0.3)

            def closed(s: socket.socket) -> bool:
                try:
                    return s.recv(1) == b""
                except (TimeoutError, BlockingIOError):
                    return False
                except ConnectionResetError:
                    return True

            shed = [closed(s) for s in socks]
            # the 3 oldest are shed for the newer ones (found in review: closing the new one instead let one
            # slowloris client keep every other client out)
            assert shed == [True] * 3 + [False] * 5, f"{shed}: the 5 newest unfinished stay open until the header timeout"
            # while the cap is full, a client that sends whole headers is still served
            assert httpx.get(f"{base}/api/runs", timeout=5).status_code == 200
            time.sleep(1.5)  # past header_timeout_s: the others are closed too
            assert all(closed(s) for s in socks)
            assert httpx.get(f"{base}/api/runs", timeout=5).status_code == 200  # and the server still serves
        finally:
            for s in socks:
                s.close()


def test_a_request_body_that_stops_arriving_is_closed_after_the_header_timeout(tmp_path: Path) -> None:
    """Found by the security review: connections that sent 1 byte of a 100-byte body stayed open, and enough
    of them made every other request a 503. A body may pause no longer than header_timeout_s."""
    with _served(tmp_path, {"ENGINEBENCH_HEADER_TIMEOUT_S": "1.0"}) as (base, port):
        s = socket.create_connection(("127.0.0.1", port))
        try:
            s.sendall(
                b"POST /api/runs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{"
            )
            s.settimeout(5.0)
            t0 = time.monotonic()
            try:
                data = s.recv(4096)
            except ConnectionResetError:
                data = b""
            waited = time.monotonic() - t0
            assert data == b"" and 0.8 < waited < 4.0, (data[:80], waited)  # closed, not answered, after about 1 s
            # a slow but steady body (a byte every 0.5 s, under the timeout) is read whole and answered
            s2 = socket.create_connection(("127.0.0.1", port))
            body = b'{"kind": "bench", "duration_s": 0.5}'
            s2.sendall(
                b"POST /api/runs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                + f"Content-Length: {len(body)}\r\nConnection: close\r\n\r\n".encode()
            )
            for k in range(0, len(body), 12):
                s2.sendall(body[k : k + 12])
                time.sleep(0.5)
            s2.settimeout(10.0)
            answer = s2.recv(4096)
            s2.close()
            assert answer.startswith(b"HTTP/1.1 201"), answer[:200]
            assert httpx.get(f"{base}/api/runs", timeout=5).status_code == 200
        finally:
            s.close()


def _read_all(s: socket.socket) -> bytes:
    """Everything the server sends until it closes the connection."""
    s.settimeout(10.0)
    data = b""
    while chunk := s.recv(65536):
        data += chunk
    return data


def test_request_headers_are_bounded_by_max_header_bytes(tmp_path: Path) -> None:
    """Found by the security review: 100 MB of request headers were read and answered. The line and headers
    together are bounded by max_header_bytes (64 KiB by default): over it, 431 with the reason, then close."""
    limit = Settings().max_header_bytes
    assert limit == 65_536
    pad = b"X-Pad: " + b"a" * 990 + b"\r\n"  # 1000 bytes a header line
    with _served(tmp_path, {}) as (base, port):

        def ask(n_lines: int) -> bytes:
            with socket.create_connection(("127.0.0.1", port)) as s:
                s.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n" + pad * n_lines + b"\r\n")
                return _read_all(s)

        assert ask(60).startswith(b"HTTP/1.1 200")  # 60 kB of headers: under the bound, served
        refused = ask(70)  # 70 kB, complete: refused whether it is measured whole or while it arrives
        assert refused.startswith(b"HTTP/1.1 431 "), refused[:200]
        head, _, body = refused.partition(b"\r\n\r\n")
        assert b"content-type: application/json" in head and b"x-content-type-options: nosniff" in head, head
        assert json.loads(body) == {  # the one error body, as every other error
            "error": {
                "status": 431,
                "code": "request_header_fields_too_large",
                "message": f"request line and headers exceed {limit} bytes (max_header_bytes)",
                "field": "headers",
            }
        }
        # a WebSocket upgrade over the bound in one packet: the same quiet 431, no upgrade attempted
        # (found in review: uvicorn then tried the upgrade and logged a traceback for each such request)
        with socket.create_connection(("127.0.0.1", port)) as s:
            s.sendall(
                b"GET /api/runs/x/stream HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n" + pad * 70 + b"\r\n"
            )
            assert _read_all(s).startswith(b"HTTP/1.1 431 ")
        # unfinished headers: refused once they pass the bound, without waiting for the blank line
        with socket.create_connection(("127.0.0.1", port)) as s:
            s.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n" + pad * 70)
            assert _read_all(s).startswith(b"HTTP/1.1 431 ")
        # a client that goes on sending is cut off long before it has sent 100 MB
        sent = 0
        with socket.create_connection(("127.0.0.1", port)) as s:
            s.settimeout(10.0)
            try:
                s.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n")
                while sent < 100_000_000:
                    s.sendall(pad * 64)
                    sent += len(pad) * 64
            except (BrokenPipeError, ConnectionResetError):
                pass
        assert sent < 20_000_000, f"{sent} bytes of headers were read"
        print(f"header flood: the connection was closed after {sent} bytes sent (socket buffers included)")
        assert httpx.get(f"{base}/api/health", timeout=5).status_code == 200  # and the server still serves
        log = (tmp_path / "serve.log").read_bytes()  # while it serves (its stop ends the workers with it)
        assert b"Traceback" not in log and b"ERROR" not in log, log.decode(errors="replace")[-3000:]


def _raw_stream(port: int, path: str) -> socket.socket:
    """A WebSocket client that completes the handshake and then never reads (a 4 KiB receive buffer)."""
    import base64

    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # before connect: the advertised window stays small
    s.settimeout(10)
    s.connect(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall(
        (
            f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
        ).encode()
    )
    head = b""
    while b"\r\n\r\n" not in head:
        head += s.recv(1)  # byte by byte: read the handshake answer and nothing after it
    assert head.startswith(b"HTTP/1.1 101"), head
    return s


def test_a_stream_client_that_never_reads_is_dropped_after_the_send_timeout(tmp_path: Path) -> None:
    """Four clients that never read hold every stream slot; each is dropped after stream_send_timeout_s
    (its slot comes back: a reading client then gets its hello), and GET /api/runs answers throughout."""
    from websockets.exceptions import InvalidStatus, WebSocketException
    from websockets.sync.client import connect

    from server.testing import start_server, stop_server

    env = {
        "ENGINEBENCH_WARM_UP": "false",
        "ENGINEBENCH_MAX_WORKERS": "1",
        "ENGINEBENCH_STREAM_SEND_TIMEOUT_S": "1.0",
        "ENGINEBENCH_WS_MAX_CONNECTIONS": "4",
        "ENGINEBENCH_LIVE_UNATTENDED_STOP_S": "0",
    }
    proc, base = start_server(tmp_path / "d", env=env, wait_for_workers=False)
    port = int(base.rsplit(":", 1)[1])
    socks: list[socket.socket] = []
    rid = None
    try:
        rid = httpx.post(f"{base}/api/runs", json={"kind": "live"}, timeout=30).json()["id"]
        path = f"/api/runs/{rid}/stream"
        socks = [_raw_stream(port, path) for _ in range(4)]

        def reader_gets_hello() -> bool:
            try:
                with connect(f"ws://127.0.0.1:{port}{path}", open_timeout=5, close_timeout=1) as ws:
                    return '"hello"' in str(ws.recv(timeout=5))
            except (InvalidStatus, WebSocketException, TimeoutError, OSError):
                return False

        assert not reader_gets_hello()  # every slot is held by a client that does not read
        list_s: list[float] = []
        deadline = time.monotonic() + 60
        while not reader_gets_hello():
            t0 = time.perf_counter()
            assert httpx.get(f"{base}/api/runs", timeout=5).status_code == 200
            list_s.append(time.perf_counter() - t0)
            assert time.monotonic() < deadline, "the clients that never read still hold their slots after 60 s"
            time.sleep(0.2)
        assert list_s, "the clients were dropped before the list was ever asked"
        # the server closed them: past what the buffers held, each socket reaches end-of-file
        for s in socks:
            s.settimeout(10)
            while True:
                try:
                    if s.recv(65536) == b"":
                        break
                except ConnectionResetError:
                    break
        print(f"GET /api/runs while 4 streams blocked: n={len(list_s)}, max {max(list_s) * 1e3:.1f} ms (machine shared)")
    finally:
        for s in socks:
            s.close()
        if rid is not None:
            httpx.post(f"{base}/api/runs/{rid}/cancel", timeout=10)
        stop_server(proc)


def test_the_served_app_believes_no_forwarded_address_unless_told(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """X-Forwarded-For from a local process neither lifts the login throttle nor names the audit's address."""
    import io

    from server.cli import main

    monkeypatch.setattr(sys, "stdin", io.StringIO("the-right-password-1\n"))
    assert main(["users", "add", "root1", "--role", "admin", "--password-stdin", "--data-dir", str(tmp_path)]) == 0
    with _served(tmp_path, {"ENGINEBENCH_AUTH": "on"}) as (base, _):
        login = f"{base}/api/auth/login"
        for _ in range(5):
            assert httpx.post(login, json={"username": "root1", "password": "wrong-password-0"}).status_code == 401
        right = {"username": "root1", "password": "the-right-password-1"}
        assert httpx.post(login, json=right).status_code == 429  # throttled
        spoofed = httpx.post(login, json=right, headers={"X-Forwarded-For": "1.2.3.4"})
        assert spoofed.status_code == 429, spoofed.text  # still the same address: still throttled


def test_a_refused_stream_is_accepted_told_why_and_closed_4401_over_a_real_server(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Refused by its dependency before the handshake, uvicorn answered a bare HTTP 403 with no reason; the
    stream now accepts, sends the ``error`` message (the REST body) and closes 4000 + status, as documented."""
    from websockets.exceptions import ConnectionClosedError
    from websockets.sync.client import connect

    from server.cli import main

    monkeypatch.setattr(sys, "stdin", io.StringIO("the-right-password-1\n"))
    assert main(["users", "add", "root1", "--role", "admin", "--password-stdin", "--data-dir", str(tmp_path)]) == 0
    with _served(tmp_path, {"ENGINEBENCH_AUTH": "on"}) as (base, _):
        with connect(base.replace("http://", "ws://") + "/api/runs/nope/stream", open_timeout=10) as ws:
            error = json.loads(ws.recv(timeout=10))
            with pytest.raises(ConnectionClosedError) as closed:
                ws.recv(timeout=10)
        assert error["type"] == "error" and error["error"]["status"] == 401 and error["error"]["field"] == "Authorization"
        assert closed.value.rcvd is not None and closed.value.rcvd.code == 4401
        assert "authentication required" in closed.value.rcvd.reason


def _refused_upgrade(port: int) -> socket.socket:
    """A raw WebSocket upgrade to a stream that does not exist; the socket then never answers the server."""
    s = socket.create_connection(("127.0.0.1", port))
    s.sendall(
        b"GET /api/runs/nope/stream HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n" % port
    )
    return s


def test_a_client_that_never_answers_the_close_frame_is_cut_off_after_the_short_close_timeout(tmp_path: Path) -> None:
    """Found in review: every refused stream ends with the server's close frame, and uvicorn waited 10 s for
    the client's answer; 15 refused sockets that never answered held 15 of ``max_connections`` (10 here),
    and every other request got 503 for those 10 s.  Now the server closes each after WS_CLOSE_TIMEOUT_S
    (2 s): all are closed within 6 s (10 s before), and the list answers again."""
    from server.connlimits import WS_CLOSE_TIMEOUT_S

    with _served(tmp_path, {"ENGINEBENCH_MAX_CONNECTIONS": "10"}) as (base, port):
        t0 = time.monotonic()
        socks = [_refused_upgrade(port) for _ in range(8)]
        try:
            for s in socks:
                s.settimeout(WS_CLOSE_TIMEOUT_S + 4)
                data = b""
                while chunk := s.recv(65536):  # read the 101, the error message, the close frame; then EOF
                    data += chunk
                assert data.startswith(b"HTTP/1.1 101") and b"\x88" in data, data[:200]
                assert b"not_found" in data and (4404).to_bytes(2, "big") in data
            closed_s = time.monotonic() - t0
        finally:
            for s in socks:
                s.close()
        assert closed_s < WS_CLOSE_TIMEOUT_S + 4, closed_s
        assert httpx.get(f"{base}/api/runs", timeout=10).status_code == 200
