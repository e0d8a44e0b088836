"""Live sessions over REST: rig limits cannot be loosened (run document, live command, limit
edit: each a 422 naming the field and the rig limit), state, alarms, reset, ranges."""

from __future__ import annotations

import time
from typing import Any

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from tests.server.conftest import wait_for, wait_terminal


def assert_422(resp: Any, field: str, *words: str) -> None:
    assert resp.status_code == 422, resp.text
    err = resp.json()["error"]
    assert err["field"] == field, err
    for w in words:
        assert w in err["message"], err


@pytest.fixture
def rig_client(tmp_path) -> Any:
    settings = Settings(
        data_dir=tmp_path / "data", max_workers=1, warm_up=False, rig_trip_speed_rpm=5000.0, rig_dyno_current_a=400.0
    )
    with TestClient(create_app(settings)) as c:
        yield c


def start(c: TestClient, **doc: Any) -> tuple[str, dict[str, str]]:
    rid = c.post(
        "/api/runs",
        json={
            "kind": "live",
            "realtime_factor": 5.0,
            "max_duration_s": 120,
            "limits": {"overspeed_warning_rpm": 4500, "overspeed_trip_rpm": 5000},
            **doc,
        },
    ).json()["id"]
    token = c.post(f"/api/runs/{rid}/lease").json()["token"]
    return rid, {"X-Lease-Token": token}


@pytest.mark.parametrize(
    ("doc", "field", "rig"),
    [
        ({"kind": "live"}, "limits.overspeed_trip_rpm", "rig_trip_speed_rpm = 5000 rpm"),  # the default 6000 rpm trip loosens it
        (
            {"kind": "bench", "limits": {"overspeed_warning_rpm": 9000, "overspeed_trip_rpm": 10000}},
            "limits.overspeed_trip_rpm",
            "rig_trip_speed_rpm",
        ),
        (
            {
                "kind": "live",
                "limits": {"overspeed_warning_rpm": 4500, "overspeed_trip_rpm": 5000},
                "plant": {"dyno": {"current_limit_a": 450}},
            },
            "plant.dyno.current_limit_a",
            "rig_dyno_current_a = 400 A",
        ),
        (
            {
                "kind": "live",
                "limits": {"overspeed_warning_rpm": 4500, "overspeed_trip_rpm": 5000},
                "plant": {"dyno": {"current_limit_a": 400}},
                "test_limits": [{"name": "overspeed", "warning": 5000, "trip": 7000}],
            },
            "test_limits.0.trip",
            "rig_trip_speed_rpm",
        ),
        (
            {"kind": "cruise", "plant": {"engine": {"fuel_cut_speed_rpm": 7000}, "dyno": {"current_limit_a": 400}}},
            "plant.engine.fuel_cut_speed_rpm",
            "rig_fuel_cut_speed_rpm = 6500 rpm",
        ),
    ],
)
def test_a_run_document_cannot_loosen_a_rig_limit(rig_client: TestClient, doc: dict[str, Any], field: str, rig: str) -> None:
    assert_422(rig_client.post("/api/runs", json=doc), field, rig, "may only tighten")


def test_a_live_command_and_a_limit_edit_cannot_loosen_a_rig_limit(rig_client: TestClient) -> None:
    c = rig_client
    rid, hdr = start(c, plant={"dyno": {"current_limit_a": 400}}, test_limits=[])
    assert_422(
        c.post(f"/api/runs/{rid}/commands", json={"setpoint_rpm": 5200}, headers=hdr), "setpoint_rpm", "rig_trip_speed_rpm"
    )
    assert_422(
        c.put(f"/api/runs/{rid}/limits", json={"name": "overspeed", "warning": 4800, "trip": 5100}, headers=hdr),
        "trip",
        "rig_trip_speed_rpm = 5000 rpm",
    )
    assert_422(
        c.put(f"/api/runs/{rid}/limits", json={"name": "dyno_current", "warning": 300, "trip": 420}, headers=hdr),
        "trip",
        "rig_dyno_current_a = 400 A",
    )
    # tightening is fine, is logged, and shows in the state
    ok = c.put(f"/api/runs/{rid}/limits", json={"name": "overspeed", "warning": 3400, "trip": 3600, "delay_s": 0.01}, headers=hdr)
    assert ok.status_code == 200, ok.text
    over = next(lim for lim in ok.json()["limits"] if lim["name"] == "overspeed")
    assert (over["trip"], over["delay_s"], over["rig_limit"]) == (3600.0, 0.01, 5000.0)
    # the setpoint range follows the tightened trip (below the 3757 rpm where the dyno stops holding 5 deg)
    assert ok.json()["ranges"]["setpoint_rpm"]["max"] == 3600.0
    # without the lease: refused
    assert c.put(f"/api/runs/{rid}/limits", json={"name": "overspeed", "warning": 3000, "trip": 3500}).status_code == 409
    c.post(f"/api/runs/{rid}/stop", headers=hdr)
    run = wait_terminal(c, rid)
    assert any(e["kind"] == "limit_change" and "overspeed 4500/5000 rpm" in e["message"] for e in run["events"])


def test_load_range_is_the_dyno_envelope_at_the_present_speed(client: TestClient) -> None:
    rid = client.post(
        "/api/runs",
        json={
            "kind": "live",
            "realtime_factor": 5.0,
            "max_duration_s": 120,
            "initial": {"speed_rpm": 2500},
            "dyno": {"setpoint_rpm": 2500},
        },
    ).json()["id"]
    hdr = {"X-Lease-Token": client.post(f"/api/runs/{rid}/lease").json()["token"]}
    state = client.get(f"/api/runs/{rid}/live").json()
    lo, hi = state["ranges"]["load_torque_nm"]["min"], state["ranges"]["load_torque_nm"]["max"]
    # Kt x 98 % of the lower of the 450 A clamp and the 449 A dyno_current trip = 0.21 x 0.98 x 449
    # (the voltage allows more braking); the clamp's own 94.5 Nm sat above the trip
    assert hi == pytest.approx(0.21 * 0.98 * 449.0)
    assert -hi <= lo < 0.0
    # in n/α the throttle's range is what the dyno holding 2500 rpm absorbs, short of the plate's 74 deg of travel
    thr = state["ranges"]["throttle_deg"]
    assert thr["min"] == 0.0 and 10.0 < thr["max"] < 74.0, thr
    for above in (thr["max"] + 0.5, 80.0):
        assert_422(
            client.post(f"/api/runs/{rid}/commands", json={"throttle_deg": above}, headers=hdr),
            "throttle_deg",
            "outside the allowed range 0.00 to ",
            " rpm (the torque the dyno holding that speed can absorb or supply)",
        )
    assert client.post(f"/api/runs/{rid}/commands", json={"throttle_deg": thr["max"] - 0.05}, headers=hdr).status_code == 200
    assert client.post(f"/api/runs/{rid}/commands", json={"throttle_deg": 6.0}, headers=hdr).status_code == 200
    assert_422(
        client.post(f"/api/runs/{rid}/commands", json={"dyno_mode": "torque", "load_torque_nm": 120}, headers=hdr),
        "load_torque_nm",
        "allowed range",
        "rpm",
    )
    assert (
        client.post(f"/api/runs/{rid}/commands", json={"dyno_mode": "torque", "load_torque_nm": 60}, headers=hdr).status_code
        == 200
    )
    client.post(f"/api/runs/{rid}/stop", headers=hdr)
    wait_terminal(client, rid)


def test_estop_safe_state_alarms_acknowledge_and_reset(client: TestClient) -> None:
    rid, hdr = start(client, limits={"overspeed_warning_rpm": 5500, "overspeed_trip_rpm": 6000}, safe_state={"tail_s": 2.0})
    assert_422(
        client.post(f"/api/runs/{rid}/reset", json={"acknowledge": True}, headers=hdr).status_code
        and client.post(f"/api/runs/{rid}/reset", json={}, headers=hdr),
        "acknowledge",
    )
    illegal = client.post(f"/api/runs/{rid}/reset", json={"acknowledge": True}, headers=hdr)
    assert illegal.status_code == 409 and illegal.json()["error"]["field"] == "state", illegal.text
    assert "the session is running; it cannot go to running" in illegal.json()["error"]["message"]
    assert client.post(f"/api/runs/{rid}/estop").json() == {"id": rid, "status": "e_stopped"}  # any client, no lease
    st = client.get(f"/api/runs/{rid}/live").json()
    assert st["state"] == "safe" and st["safe_cause"] == "e_stopped"
    # the e-stop is an alarm row: who and when, acknowledged (here by the reset) and released like a trip
    (estop,) = [a for a in st["alarms"] if a["limit"] == "emergency_stop"]
    assert (estop["level"], estop["by"], estop["limit_value"], estop["acknowledged_by"]) == ("trip", "local", None, None)
    assert estop["time_s"] == pytest.approx(st["transitions"][1]["time_s"])
    assert [t["to_state"] for t in st["transitions"]] == ["running", "e_stopped", "safe"]
    assert st["transitions"][1]["by"] == "local"  # the person (auth off: local), not the console
    wait_for(lambda: client.get(f"/api/runs/{rid}/live").json()["tail_done"], timeout_s=10, what="the coast-down tail")
    refused = client.post(f"/api/runs/{rid}/commands", json={"throttle_deg": 5}, headers=hdr)  # the state, not the input
    assert refused.status_code == 409 and refused.json()["error"]["field"] == "state", refused.text
    back = client.post(f"/api/runs/{rid}/reset", json={"acknowledge": True}, headers=hdr).json()
    assert back["state"] == "running" and back["demand"]["dyno_mode"] == "speed"
    (estop,) = [a for a in back["alarms"] if a["limit"] == "emergency_stop"]
    assert estop["acknowledged_by"] == "local" and estop["cleared_time_s"] == pytest.approx(back["transitions"][-1]["time_s"])
    assert (
        client.post(f"/api/runs/{rid}/commands", json={"throttle_deg": 5, "setpoint_rpm": 2000}, headers=hdr).status_code == 200
    )
    assert client.post(f"/api/runs/{rid}/stop", headers=hdr).status_code == 202
    run = wait_terminal(client, rid)
    assert run["status"] == "stopped"  # reset, then a normal stop
    s = run["summary"]
    assert [t["to_state"] for t in s["transitions"]] == ["running", "e_stopped", "safe", "running", "ended"]
    assert s["trip_time_s"] is None  # an emergency stop is no trip
    assert [a["action"] for a in s["action_log"]] == ["estop", "reset", "command"]
    assert [(a["limit"], a["by"]) for a in s["alarms"] if a["level"] == "trip"] == [("emergency_stop", "local")]
    # the recorded coast-down: dyno off, fuel cut, 2 s long
    sig = client.get(f"/api/runs/{rid}/signals", params={"channels": "dyno_mode,flags", "max_points": 1_000_000}).json()
    off = [k for k, m in enumerate(sig["channels"]["dyno_mode"]) if m == 0]
    assert len(off) == 2000 and all(int(sig["channels"]["flags"][k]) & 8 for k in off)


def test_a_trip_is_stored_as_a_trip_with_its_limit(client: TestClient) -> None:
    rid, hdr = start(
        client,
        limits={"overspeed_warning_rpm": 5500, "overspeed_trip_rpm": 6000},
        safe_state={"tail_s": 1.0},
        test_limits=[{"name": "engine_torque", "warning": 60, "trip": 80, "delay_s": 0.05}],
    )
    client.post(f"/api/runs/{rid}/commands", json={"throttle_deg": 12}, headers=hdr)  # ~103 Nm at 2000 rpm
    wait_for(lambda: client.get(f"/api/runs/{rid}/live").json()["state"] == "safe", timeout_s=10, what="the trip")
    st = client.get(f"/api/runs/{rid}/live").json()
    trips = [a for a in st["alarms"] if a["level"] == "trip"]
    assert trips[0]["limit"] == "engine_torque" and trips[0]["value"] > 80 and trips[0]["acknowledged_by"] is None
    assert client.post(f"/api/runs/{rid}/acknowledge", headers=hdr).status_code == 200
    acked = client.get(f"/api/runs/{rid}/live").json()["alarms"]
    assert all(a["acknowledged_by"] == "local" and a["acknowledged_at"] for a in acked)
    client.post(f"/api/runs/{rid}/stop", headers=hdr)
    run = wait_terminal(client, rid)
    assert run["status"] == "tripped" and "engine_torque trip" in run["reason"], run["reason"]
    assert run["summary"]["alarms"][0]["limit"] in ("engine_torque", "dyno_current")
    # the summary's trip time is the trip's transition (it was null for a tripped session)
    tripped = next(t for t in run["summary"]["transitions"] if t["to_state"] == "tripped")
    assert run["summary"]["trip_time_s"] == tripped["time_s"] > 0.0
    assert all(a["acknowledged_time_s"] is not None for a in acked)


def test_an_emergency_stop_does_not_wait_behind_the_apis_busy_thread(client: TestClient, monkeypatch: pytest.MonkeyPatch) -> None:
    """The API's blocking work runs on one thread (api_threads); the live-control routes have their own.  Found in
    review: three exports held an e-stop for 10.4 s.  Here a dataset list holds the API's thread until the e-stop
    has been answered: had the e-stop queued behind it, it would wait out the list's 20 s and the order would flip."""
    import threading

    rid, hdr = start(client)
    released, order = threading.Event(), []
    real = client.app.state.datasets.list  # type: ignore[attr-defined]

    def held_list(**kwargs: Any) -> Any:
        released.wait(timeout=20)
        order.append("list")
        return real(**kwargs)

    monkeypatch.setattr(client.app.state.datasets, "list", held_list)  # type: ignore[attr-defined]
    busy = threading.Thread(target=lambda: client.get("/api/datasets"))
    busy.start()
    time.sleep(0.5)  # the list is in its handler, holding the API's thread
    assert client.post(f"/api/runs/{rid}/estop", headers=hdr).status_code == 202
    order.append("estop")
    released.set()
    busy.join(timeout=30)
    assert order == ["estop", "list"], order
    assert client.post(f"/api/runs/{rid}/stop", headers=hdr).status_code == 202
    assert wait_terminal(client, rid)["status"] == "e_stopped"


def test_a_cancel_of_a_leased_session_needs_the_lease_as_a_stop_does(client: TestClient) -> None:
    """Found in review: a bare ``POST /cancel`` from another client ended a session whose lease was held, while
    ``/stop`` without the token was a 409.  The E-stop stays open to anyone (another test)."""
    rid, hdr = start(client)
    r = client.post(f"/api/runs/{rid}/cancel")
    assert r.status_code == 409 and r.json()["error"]["field"] == "X-Lease-Token", r.text
    assert client.post(f"/api/runs/{rid}/cancel", headers={"X-Lease-Token": "not-it"}).status_code == 409
    assert client.get(f"/api/runs/{rid}").json()["status"] == "running"
    assert client.post(f"/api/runs/{rid}/cancel", headers=hdr).status_code == 202
    assert wait_terminal(client, rid)["status"] == "cancelled"
