"""POST /api/tuner on a stored SS model, and tuned gains saved into a cruise run (in-process client)."""

from __future__ import annotations

from fastapi.testclient import TestClient

from tests.server.conftest import wait_terminal

ONE_POINT = {
    "kind": "cruise",
    "schedule_throttle_deg": [5.0],
    "fixed_throttle_deg": 5.0,
    "duration_s": 2.0,
    "controllers": ["gain_scheduled"],
}


def test_tune_on_a_stored_model_then_run_with_the_saved_gains(client: TestClient) -> None:
    r = client.post("/api/runs", json=ONE_POINT)
    assert r.status_code == 201, r.text
    run = wait_terminal(client, r.json()["id"], timeout_s=120.0)
    assert run["status"] == "succeeded", run["reason"]
    models = {m["method"]: m for m in client.get("/api/models", params={"run_id": run["id"]}).json()["items"]}
    tuned_gains = run["summary"]["design"]["points"][0]["gains"]

    t = client.post("/api/tuner", json={"model_id": models["ss"]["id"], "ms_target": 1.5})
    assert t.status_code == 200, t.text
    body = t.json()
    assert body["throttle_deg"] == 5.0 and body["speed_rpm"] == 2000.0
    assert body["gains"] == tuned_gains  # the tuner and the design tune the same model by the same rule
    assert abs(body["loop"]["ms"] - 1.5) < 0.01 and body["loop"]["stable"]
    assert len(body["time_s"]) == len(body["reference_speed_rpm"]) == len(body["load_speed_rpm"])

    faster = client.post("/api/tuner", json={"model_id": models["ss"]["id"], "ms_target": 2.0}).json()
    assert faster["loop"]["crossover_rad_s"] > body["loop"]["crossover_rad_s"]

    bad = client.post("/api/tuner", json={"model_id": models["tf"]["id"]})
    assert bad.status_code == 422 and bad.json()["error"]["field"] == "model_id"
    assert client.post("/api/tuner", json={"model_id": "nope"}).status_code == 404
    rng = client.post("/api/tuner", json={"model_id": models["ss"]["id"], "ms_target": 9})
    assert rng.status_code == 422 and rng.json()["error"]["field"] == "ms_target"

    # saved gains are used by a cruise run, on the same stored models, and marked as hand-edited
    saved = faster["point_gains"]  # posted back as is (found in review: gains lacked the point's throttle)
    assert saved == {"throttle_deg": 5.0, **faster["gains"]}
    r2 = client.post("/api/runs", json={**ONE_POINT, "gains": [saved], "model_ids": [models["ss"]["id"], models["tf"]["id"]]})
    assert r2.status_code == 201, r2.text
    run2 = wait_terminal(client, r2.json()["id"], timeout_s=120.0)
    assert run2["status"] == "succeeded", run2["reason"]
    point = run2["summary"]["design"]["points"][0]
    assert point["hand_edited"] and point["gains"] == faster["gains"]
    assert abs(point["loop"]["ms"] - faster["loop"]["ms"]) < 1e-9
