"""Layer 2: a real uvicorn server in a subprocess, driven over HTTP and WebSocket."""

from __future__ import annotations

import json
import time
from typing import Any

import httpx
from websockets.sync.client import connect

from tests.server.conftest import wait_for, wait_terminal


def ws_url(base_url: str, run_id: str, query: str = "") -> str:
    return base_url.replace("http://", "ws://") + f"/api/runs/{run_id}/stream" + (f"?{query}" if query else "")


def collect(base_url: str, run_id: str, *, query: str = "", timeout_s: float = 30.0, until: Any = None) -> list[dict[str, Any]]:
    """Messages of one stream until ``end`` (or ``until(msgs)`` is true)."""
    msgs: list[dict[str, Any]] = []
    deadline = time.monotonic() + timeout_s
    with connect(ws_url(base_url, run_id, query), open_timeout=10) as ws:
        while time.monotonic() < deadline:
            msg = json.loads(ws.recv(timeout=max(0.1, deadline - time.monotonic())))
            msgs.append(msg)
            if msg["type"] == "end" or (until is not None and until(msgs)):
                return msgs
    raise AssertionError(f"stream did not end within {timeout_s} s; got {len(msgs)} messages")


def test_bench_run_end_to_end_with_stream(live_server: str) -> None:
    with httpx.Client(base_url=live_server, timeout=10) as http:
        doc = {"kind": "bench", "duration_s": 20.0, "throttle": {"type": "steps", "steps": [[5.0, 12.0]]}}
        rid = http.post("/api/runs", json=doc).json()["id"]
        msgs = collect(live_server, rid, query="channels=speed_rpm,engine_torque_nm")
        assert msgs[0]["type"] == "hello"
        frames = [m for m in msgs if m["type"] == "frame"]
        assert msgs[-1] == {"type": "end", "status": "succeeded"}
        assert len(frames) >= 10
        assert [f["seq"] for f in frames] == sorted(f["seq"] for f in frames)
        assert set(frames[0]["channels"]) == {"speed_rpm", "engine_torque_nm"}
        t = [x for f in frames for x in f["t"]]
        assert t == sorted(t) and t[-1] > 19.0
        # about 100 Hz after decimation (2 points per 20 ms bucket)
        assert 0.5 * 100 * 20 < len(t) <= 1.2 * 100 * 20
        assert max(max(f["channels"]["engine_torque_nm"]) for f in frames) > 60  # the step shows
        run = wait_terminal(http, rid)
        assert run["status"] == "succeeded" and run["n_samples"] == 20_000
        late = collect(live_server, rid)
        assert [m["type"] for m in late] == ["hello", "end"]


def test_cancel_long_run(live_server: str) -> None:
    with httpx.Client(base_url=live_server, timeout=10) as http:
        rid = http.post("/api/runs", json={"kind": "bench", "duration_s": 600.0}).json()["id"]
        wait_for(lambda: http.get(f"/api/runs/{rid}").json()["status"] == "running", what="running")
        msgs = collect(live_server, rid, until=lambda m: sum(x["type"] == "frame" for x in m) >= 3)
        assert msgs[-1]["type"] == "frame"
        partial = http.get(f"/api/runs/{rid}/signals", params={"channels": "speed_rpm"}).json()
        assert partial["source"] == "stream" and partial["n_samples"] > 0
        assert http.post(f"/api/runs/{rid}/cancel").json() == {"id": rid, "status": "cancelling"}
        run = wait_terminal(http, rid, timeout_s=10)
        assert run["status"] == "cancelled" and run["reason"].startswith("cancelled by request")
        assert 0 < run["n_samples"] < 600_000
        assert 0.0 < run["progress"] < 1.0  # how far it got, not reset to 0


def test_live_session_commands_and_trip(live_server: str) -> None:
    with httpx.Client(base_url=live_server, timeout=10) as http:
        doc = {"kind": "live", "realtime_factor": 1.0, "max_duration_s": 120.0}
        rid = http.post("/api/runs", json=doc).json()["id"]
        token = http.post(f"/api/runs/{rid}/lease").json()["token"]
        hdr = {"X-Lease-Token": token}
        assert http.post(f"/api/runs/{rid}/lease").status_code == 409  # a watcher cannot take control
        with connect(ws_url(live_server, rid, "channels=speed_rpm,throttle_deg"), open_timeout=10) as ws:
            msgs: list[dict[str, Any]] = []

            def recv_until(pred: Any, timeout_s: float = 15.0) -> None:
                deadline = time.monotonic() + timeout_s
                while time.monotonic() < deadline:
                    msgs.append(json.loads(ws.recv(timeout=deadline - time.monotonic())))
                    if pred(msgs[-1]):
                        return
                raise AssertionError("stream condition not met")

            recv_until(lambda m: m["type"] == "frame")
            # torque mode with a light load and more throttle: the engine visibly speeds up
            r = http.post(
                f"/api/runs/{rid}/commands",
                json={"dyno_mode": "torque", "load_torque_nm": 20.0, "throttle_deg": 8.0},
                headers=hdr,
            )
            assert r.status_code == 200, r.text
            recv_until(lambda m: m["type"] == "frame" and m["channels"]["speed_rpm"][-1] > 2300)
            assert any(m["type"] == "event" and m["kind"] == "command" for m in msgs)
            # dyno off + wide throttle: overspeed warning, then the trip, in the simulation loop
            r = http.post(
                f"/api/runs/{rid}/commands", json={"dyno_mode": "off", "throttle_deg": 30.0, "confirm": True}, headers=hdr
            )
            assert r.status_code == 200
            recv_until(lambda m: m["type"] == "event" and m["kind"] == "trip", timeout_s=20)
            # the safe state: the session lives on, recording the coast-down, until the operator ends it
            assert http.get(f"/api/runs/{rid}/live").json()["state"] == "safe"
            assert http.post(f"/api/runs/{rid}/stop", headers=hdr).status_code == 202
            recv_until(lambda m: m["type"] == "end", timeout_s=20)
        alarms = [(m["limit"], m["level"]) for m in msgs if m["type"] == "event" and m["kind"] == "alarm"]
        kinds = [m.get("kind") for m in msgs if m["type"] == "event"]
        assert alarms[:2] == [("overspeed", "warning"), ("overspeed", "trip")]
        assert kinds.index("alarm") < kinds.index("trip")
        assert msgs[-1] == {"type": "end", "status": "tripped"}
        run = wait_terminal(http, rid)
        assert run["status"] == "tripped" and "overspeed trip" in run["reason"]
        assert {"trip", "alarm", "command"} <= {e["kind"] for e in run["events"]}
        sig = http.get(f"/api/runs/{rid}/signals", params={"channels": "speed_rpm", "max_points": 1_000_000}).json()
        assert sig["source"] == "stored" and sig["n_samples"] == run["n_samples"] > 500
        assert max(sig["channels"]["speed_rpm"]) > 5500
        assert http.post(f"/api/runs/{rid}/commands", json={"throttle_deg": 5}, headers=hdr).status_code == 409
