"""A five-step speed sweep with stationary points, run live (paced, over REST) and as a batch
``sequence`` run (worker process): the same document and seed give the same stationary
points.  Tolerance: 1e-9 relative; both runs apply every step on the same sample, so they
are in fact bit-identical (the live loop's ticks only split the same samples differently)."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from tests.server.conftest import wait_terminal

STEPS = [
    {
        "label": f"{n} rpm",
        "dyno_mode": "speed",
        "setpoint_rpm": n,
        "throttle_deg": 8.0,
        "ramps": {"speed_rpm_per_s": 1000.0},
        "settle": {"band_rpm": 5.0, "hold_s": 0.5, "timeout_s": 10.0},
        "dwell_s": 1.5,
        "record_s": 1.0,
    }
    for n in (1500.0, 2000.0, 2500.0, 3000.0, 3500.0)
]
DOC = {"seed": 4, "max_duration_s": 60.0, "noise": {"speed_noise_rpm": 0.5}, "sequence": STEPS}


def test_live_and_batch_sequences_give_the_same_stationary_points(client: TestClient) -> None:
    batch_id = client.post("/api/runs", json={"kind": "sequence", **DOC}).json()["id"]
    live = client.post("/api/runs", json={"kind": "live", "realtime_factor": 20.0, **DOC})
    assert live.status_code == 201, live.text
    live_id = live.json()["id"]
    hdr = {"X-Lease-Token": client.post(f"/api/runs/{live_id}/lease").json()["token"]}
    assert client.post(f"/api/runs/{live_id}/skip", headers={"X-Lease-Token": "wrong"}).status_code == 409
    batch, live_run = wait_terminal(client, batch_id, timeout_s=60), wait_terminal(client, live_id, timeout_s=60)
    assert batch["status"] == "succeeded" and live_run["status"] == "succeeded", (batch["reason"], live_run["reason"])
    assert client.post(f"/api/runs/{live_id}/skip", headers=hdr).status_code == 409  # ended
    a, b = batch["summary"]["stationary_points"], live_run["summary"]["stationary_points"]
    assert [p["step"] for p in a] == [1, 2, 3, 4, 5] == [p["step"] for p in b]
    for pa, pb in zip(a, b, strict=True):
        assert (pa["t0_s"], pa["t1_s"]) == (pb["t0_s"], pb["t1_s"])
        for ch in pa["mean"]:
            assert pb["mean"][ch] == pytest.approx(pa["mean"][ch], rel=1e-9, abs=1e-12), ch
            assert pb["std"][ch] == pytest.approx(pa["std"][ch], rel=1e-9, abs=1e-12), ch
    assert batch["n_samples"] == live_run["n_samples"]


def test_rerun_of_a_live_run_replays_its_action_log_bit_for_bit(client: TestClient) -> None:
    import time

    doc = {
        "kind": "live",
        "realtime_factor": 10.0,
        "max_duration_s": 60.0,
        "seed": 8,
        "noise": {"speed_noise_rpm": 1.0},
        "safe_state": {"tail_s": 0.5},
    }
    rid = client.post("/api/runs", json=doc).json()["id"]
    hdr = {"X-Lease-Token": client.post(f"/api/runs/{rid}/lease").json()["token"]}
    for cmd in ({"throttle_deg": 9.0}, {"setpoint_rpm": 2400.0}, {"dyno_mode": "torque", "load_torque_nm": 60.0}):
        time.sleep(0.15)
        assert client.post(f"/api/runs/{rid}/commands", json=cmd, headers=hdr).status_code == 200
    time.sleep(0.15)
    client.post(f"/api/runs/{rid}/estop", headers=hdr)
    time.sleep(0.2)
    assert client.post(f"/api/runs/{rid}/reset", json={"acknowledge": True}, headers=hdr).status_code == 200
    time.sleep(0.15)
    client.post(f"/api/runs/{rid}/stop", headers=hdr)
    original = wait_terminal(client, rid)
    rerun = client.post(f"/api/runs/{rid}/rerun")
    assert rerun.status_code == 201, rerun.text
    replayed = wait_terminal(client, rerun.json()["id"], timeout_s=60)
    assert replayed["kind"] == "replay" and replayed["status"] == "succeeded" and replayed["rerun_of"] == rid
    assert replayed["n_samples"] == original["n_samples"] > 1000
    names = "speed_measured_rpm,engine_torque_nm,throttle_deg,dyno_current_a,flags,dyno_mode"
    a = client.get(f"/api/runs/{rid}/signals", params={"channels": names, "max_points": 1_000_000}).json()
    b = client.get(f"/api/runs/{replayed['id']}/signals", params={"channels": names, "max_points": 1_000_000}).json()
    assert not a["decimated"] and not b["decimated"]
    assert a["t"] == b["t"]
    for name in names.split(","):
        assert a["channels"][name] == b["channels"][name], name  # bit for bit (JSON floats round-trip exactly)
    assert [t["to_state"] for t in replayed["summary"]["transitions"]] == [
        t["to_state"] for t in original["summary"]["transitions"]
    ][:-1]
