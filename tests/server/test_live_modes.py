"""The mode pairs n/T and T/n over REST: typed command and start fields (422 naming the field and
the range), the engine control designed on stored models, a batch sequence with the new pairs."""

from __future__ import annotations

from typing import Any

from fastapi.testclient import TestClient

from tests.server.conftest import wait_for, wait_terminal
from tests.server.test_live_api import assert_422

#: A short one-point cruise run: it identifies and stores the 5 deg SS and TF models.
ONE_POINT = {
    "kind": "cruise",
    "schedule_throttle_deg": [5.0],
    "fixed_throttle_deg": 5.0,
    "duration_s": 2.0,
    "controllers": ["gain_scheduled"],
}
LIVE = {"kind": "live", "realtime_factor": 5.0, "max_duration_s": 120}


def stored_model_ids(client: TestClient) -> list[str]:
    r = client.post("/api/runs", json=ONE_POINT)
    assert r.status_code == 201, r.text
    run = wait_terminal(client, r.json()["id"], timeout_s=300.0)
    assert run["status"] == "succeeded", run["reason"]
    models = {m["method"]: m["id"] for m in client.get("/api/models", params={"run_id": run["id"]}).json()["items"]}
    return [models["ss"], models["tf"]]


def test_bad_mode_fields_are_422_naming_the_field(client: TestClient) -> None:
    rid = client.post("/api/runs", json=LIVE).json()["id"]
    hdr = {"X-Lease-Token": client.post(f"/api/runs/{rid}/lease").json()["token"]}
    cmd = f"/api/runs/{rid}/commands"
    assert_422(client.post(cmd, json={"engine_mode": "torque"}, headers=hdr), "engine_mode", "engine_control")
    assert_422(client.post(cmd, json={"engine_mode": "rpm"}, headers=hdr), "engine_mode", "throttle", "torque", "speed")
    assert_422(client.post(cmd, json={"engine_torque_nm": 500}, headers=hdr), "engine_torque_nm", "400")
    assert_422(client.post(cmd, json={"engine_torque_nm": 50}, headers=hdr), "engine_torque_nm", "n/T")
    state = client.get(f"/api/runs/{rid}/live").json()
    assert state["mode_pair"] == "n/α" and state["engine_control"] is None
    assert state["demand"]["engine_mode"] == "throttle"
    client.post(f"/api/runs/{rid}/stop", headers=hdr)
    wait_terminal(client, rid)

    bad_pair = client.post("/api/runs", json={**LIVE, "engine_control": {"mode": "speed"}})
    assert_422(bad_pair, "engine_control.mode", "not a mode pair", "T/n")
    assert_422(
        client.post("/api/runs", json={**LIVE, "engine_control": {"speed_controller": "pid"}}), "engine_control.speed_controller"
    )
    assert_422(
        client.post("/api/runs", json={**LIVE, "engine_control": {"speed_controller": "tuned"}}),
        "engine_control.speed_controller",
        "saved gains",
    )
    assert_422(
        client.post("/api/runs", json={**LIVE, "engine_control": {"model_ids": ["nope"]}}),
        "engine_control.model_ids.0",
        "no stored model",
    )
    seq = {"kind": "sequence", "sequence": [{"dyno_mode": "torque", "engine_mode": "torque"}]}
    assert_422(client.post("/api/runs", json=seq), "sequence.0", "not a mode pair")


def test_switch_modes_over_rest_and_run_a_sequence_batch(client: TestClient) -> None:
    ids = stored_model_ids(client)
    ec = {"schedule_throttle_deg": [5.0], "fixed_throttle_deg": 5.0, "model_ids": ids, "speed_controller": "gain_scheduled_dob"}
    r = client.post("/api/runs", json={**LIVE, "initial": {"throttle_deg": 5.0}, "engine_control": ec})
    assert r.status_code == 201, r.text
    rid = r.json()["id"]
    hdr = {"X-Lease-Token": client.post(f"/api/runs/{rid}/lease").json()["token"]}
    cmd = f"/api/runs/{rid}/commands"
    state = client.get(f"/api/runs/{rid}/live").json()
    assert "gain_scheduled_dob" in state["engine_control"] and "torque PI" in state["engine_control"]
    hi = state["ranges"]["engine_torque_nm"]["max"]
    # what the dyno holding 2000 rpm absorbs (the load's own top there), below full throttle's 200-300 Nm
    assert hi == state["ranges"]["load_torque_nm"]["max"] and 60.0 < hi < 200.0
    assert_422(
        client.post(cmd, json={"engine_mode": "torque", "engine_torque_nm": hi + 5.0}, headers=hdr),
        "engine_torque_nm",
        "allowed range",
        "rpm",
    )

    d = client.post(cmd, json={"engine_mode": "torque", "engine_torque_nm": 60.0}, headers=hdr)
    assert d.status_code == 200, d.text
    assert d.json()["engine_mode"] == "torque" and d.json()["engine_torque_nm"] == 60.0
    wait_for(lambda: abs(client.get(f"/api/runs/{rid}/live").json()["readouts"]["engine_torque_nm"] - 60.0) < 0.5, timeout_s=60.0)
    assert_422(client.post(cmd, json={"throttle_deg": 10.0}, headers=hdr), "throttle_deg", "torque control")

    d = client.post(
        cmd, json={"dyno_mode": "torque", "engine_mode": "speed", "setpoint_rpm": 2100.0, "load_torque_nm": 40.0}, headers=hdr
    )
    assert d.status_code == 200, d.text
    assert client.get(f"/api/runs/{rid}/live").json()["mode_pair"] == "T/n"
    wait_for(lambda: abs(client.get(f"/api/runs/{rid}/live").json()["readouts"]["speed_rpm"] - 2100.0) < 2.0, timeout_s=60.0)
    client.post(f"/api/runs/{rid}/stop", headers=hdr)
    run = wait_terminal(client, rid)
    modes = [e for e in run["events"] if e["kind"] == "mode"]
    assert [m["message"].split(" -> ")[1].split()[0] for m in modes] == ["n/T", "T/n"]
    assert all(m["by"] == "local" for m in modes)  # who did it: the principal (local, without auth)

    steps: list[dict[str, Any]] = [
        {"label": "n/T 70", "engine_mode": "torque", "engine_torque_nm": 70.0, "dwell_s": 3.0, "record_s": 1.0},
        {
            "label": "T/n 2100",
            "dyno_mode": "torque",
            "engine_mode": "speed",
            "setpoint_rpm": 2100.0,
            "load_torque_nm": 40.0,
            "settle": {"band_rpm": 2.0, "hold_s": 0.5, "timeout_s": 10.0},
            "dwell_s": 2.0,
            "record_s": 1.0,
        },
    ]
    r = client.post("/api/runs", json={"kind": "sequence", "max_duration_s": 60, "engine_control": ec, "sequence": steps})
    assert r.status_code == 201, r.text
    seq = wait_terminal(client, r.json()["id"], timeout_s=300.0)
    assert seq["status"] == "succeeded", seq["reason"]
    points = {p["label"]: p for p in seq["summary"]["stationary_points"]}
    assert abs(points["n/T 70"]["mean"]["engine_torque_nm"] - 70.0) < 0.3
    assert abs(points["T/n 2100"]["mean"]["speed_rpm"] - 2100.0) < 1.0
