"""Layer 1: in-process client, exact JSON assertions, fresh SQLite per test."""

from __future__ import annotations

import io
import json
import time
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from fastapi.testclient import TestClient

from engine_core.config import RUN_KINDS
from engine_core.plant.layout import CHANNELS
from server.app import create_app
from server.permissions import iter_routes
from server.settings import Settings
from tests.server.conftest import wait_terminal

ERROR_KEYS = {"status", "code", "message", "field"}


def assert_error(resp, status: int, code: str, field: str | None) -> dict:
    assert resp.status_code == status, resp.text
    body = resp.json()
    assert set(body) == {"error"}
    assert set(body["error"]) == ERROR_KEYS
    assert body["error"]["status"] == status
    assert body["error"]["code"] == code
    assert body["error"]["field"] == field
    assert isinstance(body["error"]["message"], str) and body["error"]["message"]
    return body["error"]


def test_health_and_meta(client: TestClient) -> None:
    health = client.get("/api/health").json()
    assert {k: health[k] for k in ("status", "workers_ready", "active_jobs", "live_sessions", "failing")} == {
        "status": "ok",
        "workers_ready": True,
        "active_jobs": 0,
        "live_sessions": 0,
        "failing": [],
    }
    assert [c["name"] for c in health["checks"]] == ["database", "data_dir", "workers"]  # details: test_faults.py
    meta = client.get("/api/meta").json()
    assert meta["run_kinds"] == list(RUN_KINDS)
    assert meta["channels"] == [{"name": n, "unit": u} for n, u in CHANNELS]
    assert meta["limits"]["max_run_duration_s"] == 120.0
    # the paper's published figures (engine_core.paper), e.g. Table 8: GS + DOB, ramp up, 28 rpm
    assert meta["paper_figures"]["cruise"]["ramp_up"]["gain_scheduled_dob"]["max_deviation_rpm"] == 28.0
    r = client.get(meta["plotly_url"])
    assert r.status_code == 200 and "immutable" in r.headers["cache-control"]
    head = client.head(meta["plotly_url"])  # proxies and link checkers ask with HEAD
    assert head.status_code == 200 and head.headers["content-length"] == str(len(r.content)) and not head.content
    assert client.get("/favicon.ico").headers["content-type"] == "image/x-icon"


def test_create_get_list(client: TestClient) -> None:
    r = client.post("/api/runs", json={"kind": "bench", "duration_s": 2.0, "label": "warm idle", "seed": 7})
    assert r.status_code == 201
    created = r.json()
    rid = created["id"]
    assert created == {
        "id": rid,
        "kind": "bench",
        "status": "queued",
        "url": f"/api/runs/{rid}",
        "stream_url": f"/api/runs/{rid}/stream",
    }
    run = wait_terminal(client, rid)
    assert run["status"] == "succeeded"
    assert run["reason"] == ""
    assert run["label"] == "warm idle" and run["seed"] == 7 and run["notes"] == ""
    assert run["n_samples"] == 2000 and run["sim_duration_s"] == pytest.approx(2.0)
    assert run["progress"] == 1.0
    assert run["config"]["duration_s"] == 2.0 and run["config"]["kind"] == "bench"
    assert run["code_version"].startswith("0.1.0")
    assert run["summary"]["n_samples"] == 2000
    assert run["models"] == [] and run["live"] is None
    assert run["started_at"] and run["finished_at"] and run["wall_duration_s"] > 0
    listing = client.get("/api/runs").json()
    assert listing["total"] == 1 and listing["limit"] == 50 and listing["offset"] == 0
    assert listing["items"][0]["id"] == rid


def test_list_filters_sort_pagination_and_annotation(client: TestClient) -> None:
    ids = []
    for k, d in enumerate([1.0, 3.0, 2.0]):
        ids.append(client.post("/api/runs", json={"kind": "bench", "duration_s": d, "label": f"run-{k}"}).json()["id"])
    for rid in ids:
        wait_terminal(client, rid)
    by_duration = [r["id"] for r in client.get("/api/runs", params={"sort": "duration"}).json()["items"]]
    assert by_duration == [ids[0], ids[2], ids[1]]
    newest_first = [r["id"] for r in client.get("/api/runs").json()["items"]]
    assert newest_first == ids[::-1]
    page = client.get("/api/runs", params={"limit": 1, "offset": 1, "sort": "created_at"}).json()
    assert [r["id"] for r in page["items"]] == [ids[1]] and page["total"] == 3
    r = client.patch(f"/api/runs/{ids[2]}", json={"label": "dyno sweep", "notes": "baseline 100% fuel"})
    assert r.status_code == 200 and r.json()["label"] == "dyno sweep" and r.json()["notes"] == "baseline 100% fuel"
    found = client.get("/api/runs", params={"q": "sweep"}).json()
    assert [x["id"] for x in found["items"]] == [ids[2]]
    assert client.get("/api/runs", params={"q": "baseline 100%"}).json()["total"] == 1
    assert client.get("/api/runs", params={"q": "_"}).json()["total"] == 0
    assert client.get("/api/runs", params={"status": "succeeded", "kind": "bench"}).json()["total"] == 3
    assert client.get("/api/runs", params={"kind": "live"}).json()["total"] == 0
    assert client.get("/api/runs", params={"created_after": "2999-01-01T00:00:00Z"}).json()["total"] == 0
    # times without a zone, and bare dates, are UTC (they gave a 500)
    for naive in ("2999-01-01T00:00:00", "2999-01-01"):
        r = client.get("/api/runs", params={"created_after": naive})
        assert r.status_code == 200 and r.json()["total"] == 0, r.text
    assert client.get("/api/runs", params={"created_before": "2999-01-01"}).json()["total"] > 0


def test_signals_decimation_keeps_peaks_and_exports(client: TestClient) -> None:
    doc = {
        "kind": "bench",
        "duration_s": 4.0,
        "throttle": {"type": "steps", "initial_deg": 5.0, "steps": [[1.0, 15.0], [2.0, 5.0]]},
    }
    rid = client.post("/api/runs", json=doc).json()["id"]
    assert wait_terminal(client, rid)["status"] == "succeeded"
    full = client.get(f"/api/runs/{rid}/signals", params={"channels": "engine_torque_nm", "max_points": 1_000_000}).json()
    assert full["n_samples"] == 4000 and not full["decimated"] and len(full["t"]) == 4000
    dec = client.get(f"/api/runs/{rid}/signals", params={"channels": "engine_torque_nm,speed_rpm", "max_points": 100}).json()
    assert dec["decimated"] and len(dec["t"]) <= 100 and dec["source"] == "stored"
    assert dec["units"] == {"engine_torque_nm": "Nm", "speed_rpm": "rpm"}
    torque = np.asarray(full["channels"]["engine_torque_nm"])
    # min/max buckets keep the extremes exactly (float32 storage is the only rounding)
    assert max(dec["channels"]["engine_torque_nm"]) == pytest.approx(torque.max(), rel=1e-6)
    assert min(dec["channels"]["engine_torque_nm"]) == pytest.approx(torque.min(), rel=1e-6)
    win = client.get(f"/api/runs/{rid}/signals", params={"channels": "speed_rpm", "t0": 1.0, "t1": 1.5}).json()
    assert win["n_samples"] == 501 and win["t"][0] == pytest.approx(1.0) and win["t"][-1] == pytest.approx(1.5)

    csv = client.get(f"/api/runs/{rid}/export.csv")
    assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
    lines = csv.text.splitlines()
    assert lines[0].split(",")[:3] == ["time_s [s]", "speed_rpm [rpm]", "speed_measured_rpm [rpm]"]
    assert len(lines) == 4001

    pqr = client.get(f"/api/runs/{rid}/export.parquet")
    table = pq.read_table(io.BytesIO(pqr.content))
    assert table.num_rows == 4000 and table.column_names == [n for n, _ in CHANNELS]
    meta = table.schema.metadata
    assert json.loads(meta[b"enginebench.config"])["throttle"]["steps"] == [[1.0, 15.0], [2.0, 5.0]]
    assert meta[b"enginebench.engine_core_version"] == b"0.1.0"
    assert table.schema.field("speed_rpm").metadata == {b"unit": b"rpm"}


def test_an_export_runs_on_its_own_threads_not_the_apis(client: TestClient, monkeypatch: pytest.MonkeyPatch) -> None:
    """The API's blocking work runs on one thread (api_threads); exports have their own.  Found in review: exports
    encoded their chunks on the API's thread, so every other request queued behind a long one.  Here an export's
    chunk is held until the list has been answered: had the list queued behind it, the order would flip."""
    import threading

    rid = client.post("/api/runs", json={"kind": "bench", "duration_s": 1.0}).json()["id"]
    assert wait_terminal(client, rid)["status"] == "succeeded"
    released, order = threading.Event(), []
    signals = client.app.state.service.signals  # type: ignore[attr-defined]
    real = signals.export_csv

    def held_export(run_id: str) -> Any:
        name, body = real(run_id)

        def chunks() -> Any:
            released.wait(timeout=20)
            order.append("export")
            yield from body

        return name, chunks()

    monkeypatch.setattr(signals, "export_csv", held_export)
    exported: list[int] = []
    busy = threading.Thread(target=lambda: exported.append(len(client.get(f"/api/runs/{rid}/export.csv").text.splitlines())))
    busy.start()
    time.sleep(0.5)  # the export's first chunk is being made, on an export thread
    assert client.get("/api/runs").status_code == 200
    order.append("list")
    released.set()
    busy.join(timeout=30)
    assert order == ["list", "export"], order
    assert exported == [1001]  # header + 1000 samples at 1 kHz: the held export still completes


def test_rerun_reproduces_signals(client: TestClient) -> None:
    doc = {
        "kind": "bench",
        "duration_s": 2.0,
        "seed": 11,
        "noise": {"speed_noise_rpm": 5.0, "flange_noise_nm": 1.0},
        "throttle": {"type": "prbs", "offset_deg": 8.0, "amplitude_deg": 2.0, "seed": 3},
    }
    first = client.post("/api/runs", json=doc).json()["id"]
    wait_terminal(client, first)
    client.patch(f"/api/runs/{first}", json={"label": "prbs 8 deg, renamed"})
    r = client.post(f"/api/runs/{first}/rerun")
    assert r.status_code == 201
    second = r.json()["id"]
    rerun = wait_terminal(client, second)
    assert rerun["rerun_of"] == first and rerun["status"] == "succeeded"
    assert rerun["label"] == "prbs 8 deg, renamed"  # the run's current label, not the one it was created with
    a = client.get(f"/api/runs/{first}/signals", params={"max_points": 1_000_000}).json()
    b = client.get(f"/api/runs/{second}/signals", params={"max_points": 1_000_000}).json()
    assert a["channels"] == b["channels"] and a["t"] == b["t"]
    assert np.std(a["channels"]["speed_measured_rpm"]) > 0  # the noise is really there


def test_delete_run(client: TestClient) -> None:
    rid = client.post("/api/runs", json={"kind": "bench", "duration_s": 0.5}).json()["id"]
    wait_terminal(client, rid)
    assert client.delete(f"/api/runs/{rid}").status_code == 204
    assert_error(client.get(f"/api/runs/{rid}"), 404, "not_found", "id")


def test_models_empty(client: TestClient) -> None:
    assert client.get("/api/models").json() == {
        "items": [],
        "total": 0,
        "has_more": False,
        "next_cursor": None,
        "limit": 50,
        "offset": 0,
    }
    assert_error(client.get("/api/models/nope"), 404, "not_found", "id")


# --- the error shape, for every kind of error ----------------------------------------------
def test_error_404_unknown_run(client: TestClient) -> None:
    for path in ("/api/runs/nope", "/api/runs/nope/signals", "/api/runs/nope/export.csv"):
        assert_error(client.get(path), 404, "not_found", "id")
    assert_error(client.post("/api/runs/nope/cancel"), 404, "not_found", "id")
    assert_error(client.get("/api/no-such-route"), 404, "not_found", None)


def test_error_422_config_names_field_and_range(client: TestClient) -> None:
    err = assert_error(
        client.post("/api/runs", json={"kind": "bench", "initial": {"throttle_deg": 120}}), 422, "invalid", "initial.throttle_deg"
    )
    assert "90" in err["message"]
    err = assert_error(client.post("/api/runs", json={"kind": "bench", "duration_s": 500}), 422, "invalid", "duration_s")
    assert "120" in err["message"]
    assert_error(client.post("/api/runs", json={"duration_s": 1}), 422, "invalid", "kind")
    err = assert_error(client.post("/api/runs", json={"kind": "warp"}), 422, "invalid", "kind")
    assert "bench" in err["message"]
    assert_error(
        client.post("/api/runs", content=b"{not json", headers={"content-type": "application/json"}), 422, "invalid", "<body>"
    )


def test_error_422_request_validation(client: TestClient) -> None:
    err = assert_error(client.get("/api/runs", params={"limit": 0}), 422, "invalid", "limit")
    assert "1" in err["message"]
    assert_error(client.get("/api/runs", params={"sort": "sideways"}), 422, "invalid", "sort")
    assert_error(client.patch("/api/runs/x", json={"label": "a" * 500}), 422, "invalid", "label")
    rid = client.post("/api/runs", json={"kind": "bench", "duration_s": 0.2}).json()["id"]
    wait_terminal(client, rid)
    assert_error(client.get(f"/api/runs/{rid}/signals", params={"channels": "speed_rpm,warp_factor"}), 422, "invalid", "channels")


def test_error_409_state_conflicts(client: TestClient) -> None:
    rid = client.post("/api/runs", json={"kind": "bench", "duration_s": 0.2}).json()["id"]
    wait_terminal(client, rid)
    assert_error(client.post(f"/api/runs/{rid}/cancel"), 409, "conflict", "status")
    assert_error(client.post(f"/api/runs/{rid}/commands", json={"throttle_deg": 10}), 409, "wrong_kind", "kind")
    assert_error(client.post(f"/api/runs/{rid}/lease"), 409, "wrong_kind", "kind")


def test_error_413_oversized_body(client: TestClient, settings) -> None:
    big = json.dumps({"kind": "bench", "label": "x" * (settings.max_body_bytes + 10)})
    assert_error(
        client.post("/api/runs", content=big, headers={"content-type": "application/json"}), 413, "payload_too_large", None
    )


def test_live_session_in_process(client: TestClient) -> None:
    created = client.post("/api/runs", json={"kind": "live", "realtime_factor": 5.0, "max_duration_s": 60})
    rid = created.json()["id"]
    assert created.headers["location"] == f"/api/runs/{rid}"
    assert client.get(f"/api/runs/{rid}").json()["status"] == "running"
    bad_window = client.get(f"/api/runs/{rid}/signals", params={"t0": 2.0, "t1": 1.0})
    assert bad_window.status_code == 422 and bad_window.json()["error"]["field"] == "t1"
    assert_error(client.post(f"/api/runs/{rid}/commands", json={"throttle_deg": 10}), 409, "conflict", "X-Lease-Token")
    lease = client.post(f"/api/runs/{rid}/lease").json()
    assert lease["expires_in_s"] == 30.0
    assert_error(client.post(f"/api/runs/{rid}/lease"), 409, "conflict", "X-Lease-Token")  # someone else
    assert client.post(f"/api/runs/{rid}/lease", headers={"X-Lease-Token": lease["token"]}).json()["token"] == lease["token"]
    hdr = {"X-Lease-Token": lease["token"]}
    assert_error(client.post(f"/api/runs/{rid}/commands", json={"throttle_deg": 95}, headers=hdr), 422, "invalid", "throttle_deg")
    empty = client.post(f"/api/runs/{rid}/commands", json={}, headers=hdr)
    assert empty.status_code == 422 and "at least one of throttle_deg" in empty.json()["error"]["message"], empty.text
    d = client.post(f"/api/runs/{rid}/commands", json={"throttle_deg": 12.5}, headers=hdr).json()
    assert {k: d[k] for k in ("throttle_deg", "dyno_mode", "setpoint_rpm", "load_torque_nm", "engine_mode")} == {
        "throttle_deg": 12.5,
        "dyno_mode": "speed",
        "setpoint_rpm": 2000.0,
        "load_torque_nm": 0.0,
        "engine_mode": "throttle",
    }
    assert d["engine_torque_nm"] > 0.0  # the n/T set-point follows the engine's torque, for a bumpless switch
    assert client.get(f"/api/runs/{rid}").json()["live"] == {
        "lease_held": True,
        "demand": d,
        "state": "running",
        "lease_holder": "local",
    }
    assert client.post(f"/api/runs/{rid}/stop", headers=hdr).status_code == 202
    run = wait_terminal(client, rid)
    assert run["status"] == "stopped" and run["reason"].startswith("stopped by local")
    assert [e["message"] for e in run["events"] if e["kind"] == "command"] == [
        "local: throttle 5 -> 12.5 deg"
    ]  # the user who sent it
    sig = client.get(f"/api/runs/{rid}/signals", params={"channels": "throttle_command_deg"}).json()
    assert sig["source"] == "stored" and sig["n_samples"] == run["n_samples"] > 0, (run, sig)


def test_live_session_stops_once_nobody_holds_the_lease(tmp_path) -> None:
    """The watchdog: a closed tab or a dead script never leaves a session running unattended."""
    settings = Settings(data_dir=tmp_path / "data", max_workers=1, warm_up=False, live_lease_s=0.4, live_unattended_stop_s=1.0)
    with TestClient(create_app(settings)) as c:
        rid = c.post("/api/runs", json={"kind": "live", "realtime_factor": 5.0}).json()["id"]
        token = c.post(f"/api/runs/{rid}/lease").json()["token"]
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:  # renewed well within the lease: the session stays up
            assert c.post(f"/api/runs/{rid}/lease", headers={"X-Lease-Token": token}).status_code == 200
            time.sleep(0.1)
        assert c.get(f"/api/runs/{rid}").json()["status"] == "running"
        t_left = time.monotonic()  # the client goes away; the lease lapses after 0.4 s, the stop 1 s later
        run = wait_terminal(c, rid, timeout_s=10)
        assert 1.0 < time.monotonic() - t_left < 5.0
        assert run["status"] == "unattended" and "no client held the control lease for 1 s" in run["reason"], run["reason"]
        assert [e["kind"] for e in run["events"]].count("unattended_stop") == 1
        assert run["n_samples"] > 0


def test_an_expired_lease_renewed_with_its_own_token_keeps_it(tmp_path) -> None:
    """Two renewals of one console that cross after the lease lapsed (the page and its session bar)
    both succeed with the same token; once another client took the lapsed lease, the old token is refused."""
    settings = Settings(data_dir=tmp_path / "data", max_workers=1, warm_up=False, live_lease_s=0.3, live_unattended_stop_s=30.0)
    with TestClient(create_app(settings)) as c:
        rid = c.post("/api/runs", json={"kind": "live", "realtime_factor": 1.0, "max_duration_s": 60}).json()["id"]
        token = c.post(f"/api/runs/{rid}/lease").json()["token"]
        time.sleep(0.5)  # lapsed
        again = [c.post(f"/api/runs/{rid}/lease", headers={"X-Lease-Token": token}) for _ in range(2)]
        assert [r.status_code for r in again] == [200, 200]
        assert {r.json()["token"] for r in again} == {token}
        time.sleep(0.5)  # lapsed again, and another client takes it
        other = c.post(f"/api/runs/{rid}/lease").json()["token"]
        assert other != token
        refused = c.post(f"/api/runs/{rid}/lease", headers={"X-Lease-Token": token})
        assert refused.status_code == 409 and refused.json()["error"]["field"] == "X-Lease-Token"
        assert c.post(f"/api/runs/{rid}/stop", headers={"X-Lease-Token": other}).status_code == 202


def test_openapi_documents_the_real_error_body(client: TestClient) -> None:
    import jsonschema

    spec = client.get("/openapi.json").json()
    post = spec["paths"]["/api/runs"]["post"]["responses"]
    for status in ("401", "403", "413", "422", "409", "429", "503"):
        assert post[status]["content"]["application/json"]["schema"] == {"$ref": "#/components/schemas/ErrorResponse"}, status
    assert "HTTPValidationError" not in json.dumps(spec)
    assert "WS /api/runs/{run_id}/stream" in spec["info"]["description"]
    # a real 422 conforms to the documented schema
    body = client.post("/api/runs", json={"kind": "bench", "duration_s": -1}).json()
    schema = {**spec["components"]["schemas"]["ErrorResponse"], "components": spec["components"]}
    jsonschema.validate(body, schema)  # its $refs resolve in the embedded components
    assert body["error"]["field"] == "duration_s"


def test_openapi_documents_every_refusal_a_routes_permission_can_give(client: TestClient) -> None:
    """401 where a role is needed, 403 where the role is above the lowest or the owner is checked, 429 where a quota is."""
    paths = client.get("/openapi.json").json()["paths"]
    error = {"$ref": "#/components/schemas/ErrorResponse"}
    checked = 0
    for route in iter_routes(client.app):
        perm = route.permission
        if route.websocket or perm is None or perm.role is None or route.path not in paths:
            continue
        for method in route.methods - {"HEAD"}:
            responses = paths[route.path][method.lower()]["responses"]
            wanted = {"401", *(["403"] if perm.role != "viewer" or perm.owner else []), *(["429"] if perm.quota else [])}
            for status in wanted:
                assert responses.get(status, {}).get("content", {}).get("application/json", {}).get("schema") == error, (
                    method,
                    route.path,
                    status,
                )
            checked += 1
    assert checked >= 40, checked


def test_cancel_ends_a_live_session_as_a_cancel_not_an_emergency_stop(client: TestClient) -> None:
    rid = client.post("/api/runs", json={"kind": "live", "realtime_factor": 5.0, "max_duration_s": 60}).json()["id"]
    hdr = {"X-Lease-Token": client.post(f"/api/runs/{rid}/lease").json()["token"]}  # another client holds control ...
    assert client.post(f"/api/runs/{rid}/stop").status_code == 409  # ... so a normal stop needs its token
    assert client.post(f"/api/runs/{rid}/cancel").status_code == 409  # and so does a cancel (only the e-stop does not)
    assert client.post(f"/api/runs/{rid}/cancel", headers=hdr).json() == {"id": rid, "status": "cancelling"}
    run = wait_terminal(client, rid)
    assert run["status"] == "cancelled" and run["reason"].startswith("cancelled by request at"), run["reason"]
    assert [e["kind"] for e in run["events"] if e["kind"] != "state"] == ["cancelled"]
    assert [(t["from_state"], t["to_state"]) for t in run["summary"]["transitions"]] == [
        ("starting", "running"),
        ("running", "ended"),
    ]


def test_stream_hello_tells_the_runs_real_status(client: TestClient) -> None:
    """The stream's hello carries the stored status: a queued run says queued, not running."""
    from tests.server.conftest import wait_for

    first = client.post("/api/runs", json={"kind": "bench", "duration_s": 100.0}).json()["id"]
    second = client.post("/api/runs", json={"kind": "bench", "duration_s": 100.0}).json()["id"]  # one worker: queued
    try:
        wait_for(lambda: client.get(f"/api/runs/{first}").json()["status"] == "running", what="first run running")
        for run_id, status in ((second, "queued"), (first, "running")):
            with client.websocket_connect(f"/api/runs/{run_id}/stream") as ws:
                hello = ws.receive_json()
                assert hello["type"] == "hello" and hello["status"] == status, hello
    finally:
        for run_id in (second, first):
            client.post(f"/api/runs/{run_id}/cancel")


def test_every_operation_documents_the_checks_every_request_passes(client: TestClient) -> None:
    """Found in review: an unknown query parameter's 422 was real but undocumented on operations without
    parameters, the Host check's 400 was documented nowhere, and two routes' own refusals were missing or
    generic. Oracle: what the server answers, read against what the spec says for that operation."""
    spec = client.get("/openapi.json").json()
    paths = spec["paths"]
    answered = 0
    for path, ops in paths.items():
        for method, op in ops.items():
            assert {"400", "422"} <= set(op["responses"]), (method, path)
        if "{" in path or "get" not in ops or path.endswith("/stream"):
            continue
        r = client.get(path, params={"zz_unknown": "1"})
        if r.status_code == 422 and r.json()["error"]["field"] == "zz_unknown":
            answered += 1
    assert answered >= 10, answered  # the real 422s the loop saw (each documented, above)
    bad_host = client.get("/api/health", headers={"Host": "evil.example"})
    assert bad_host.status_code == 400 and bad_host.json()["error"]["code"] == "invalid_host"
    assert paths["/api/auth/login"]["post"]["responses"]["401"]["description"].startswith("Wrong user name or password")
    assert client.post("/api/tokens", json={"name": "x"}).status_code == 409  # this fixture's server has auth off
    # found in review: a login on it opened a session and answered auth_enabled: true
    login = client.post("/api/auth/login", json={"username": "local", "password": "x" * 12})
    assert login.status_code == 409 and login.json()["error"]["field"] == "auth", login.text
    assert "set-cookie" not in login.headers
    assert "Authentication is off" in paths["/api/auth/login"]["post"]["responses"]["409"]["description"]
    assert "Authentication is off" in paths["/api/tokens"]["post"]["responses"]["409"]["description"]
