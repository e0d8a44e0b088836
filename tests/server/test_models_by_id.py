"""Identified models are stored with their run and a validation run can reference them by id."""

from __future__ import annotations

from fastapi.testclient import TestClient

from tests.server.conftest import wait_terminal


def test_identify_then_validate_stored_models_by_id(client: TestClient) -> None:
    r = client.post(
        "/api/runs",
        json={"kind": "identification", "methods": ["ss", "hw"], "validation": ["steps"], "excitation": {"duration_s": 10.0}},
    )
    assert r.status_code == 201, r.text
    run = wait_terminal(client, r.json()["id"], timeout_s=120.0)
    assert run["status"] == "succeeded", run["reason"]
    models = client.get("/api/models", params={"run_id": run["id"]}).json()["items"]
    assert sorted(m["name"].split(" ")[0] for m in models) == ["hw", "ss"]
    detail = client.get(f"/api/models/{models[0]['id']}").json()
    assert detail["data"]["model"]["method"] == detail["data"]["method"] == models[0]["name"].split(" ")[0]
    # Signals of a non-bench kind: its own channels, with units from their names.
    sig = client.get(
        f"/api/runs/{run['id']}/signals", params={"channels": "torque_reconstructed_nm,ss_simulated_nm", "max_points": 500}
    ).json()
    assert sig["units"] == {"torque_reconstructed_nm": "Nm", "ss_simulated_nm": "Nm"}
    listed = {c["name"]: c["unit"] for c in client.get(f"/api/runs/{run['id']}").json()["channels"]}
    assert listed["torque_reconstructed_nm"] == "Nm" and listed["speed_error_rpm"] == "rpm" and "time_s" not in listed

    v = client.post("/api/runs", json={"kind": "validation", "model_ids": [m["id"] for m in models], "sequences": ["63_64_nm"]})
    assert v.status_code == 201, v.text
    val = wait_terminal(client, v.json()["id"], timeout_s=120.0)
    assert val["status"] == "succeeded", val["reason"]
    assert set(val["summary"]["rmse"]["63_64_nm"]) == {"ss", "hw"}
    assert val["summary"]["model_ids"] == [m["id"] for m in models]
    assert val["summary"]["operating_throttle_deg"] == 5.0
    assert val["config"]["throttle_deg"] == 5.0 and sorted(val["config"]["methods"]) == ["hw", "ss"]  # taken from the models
    # a wrong set of stored models is refused at once, naming the entry, before anything runs
    ss_id = next(m["id"] for m in models if m["name"].startswith("ss"))
    for doc, field in (
        ({"model_ids": [ss_id, ss_id]}, "model_ids.1"),  # one model per type
        ({"model_ids": [ss_id], "throttle_deg": 10.0}, "throttle_deg"),  # they were identified at 5 deg
        ({"model_ids": [ss_id], "speed_rpm": 2500.0}, "model_ids.0"),  # and at 2000 rpm
        ({"models": [{"method": "ss", "model": {}}]}, "models"),  # embedded documents are the server's job
        (
            {"model_ids": [next(m["id"] for m in models if m["name"].startswith("hw"))]},
            "kp_deg_per_nm",
        ),  # the PI is tuned on an SS model
    ):
        r = client.post("/api/runs", json={"kind": "validation", "sequences": ["63_64_nm"], **doc})
        assert r.status_code == 422 and r.json()["error"]["field"] == field, (doc, r.text)
    before = client.get("/api/runs").json()["total"]
    assert client.post("/api/runs", json={"kind": "cruise", "model_ids": [ss_id]}).json()["error"]["field"] == "model_ids"
    assert client.get("/api/runs").json()["total"] == before  # nothing stored


def test_unknown_model_id_is_a_422_naming_the_entry(client: TestClient) -> None:
    r = client.post("/api/runs", json={"kind": "validation", "model_ids": ["nope"]})
    assert r.status_code == 422
    err = r.json()["error"]
    assert err["field"] == "model_ids.0" and "nope" in err["message"]


def test_deeply_nested_body_is_a_422_not_a_500(client: TestClient) -> None:
    r = client.post("/api/runs", content=b"[" * 100_000, headers={"content-type": "application/json"})
    assert r.status_code == 422
    assert r.json()["error"]["field"] == "<body>"


def test_cruise_reuses_the_models_of_an_earlier_cruise_run_by_id(client: TestClient) -> None:
    doc = {"kind": "cruise", "duration_s": 4.0, "controllers": ["gain_scheduled"], "schedule_throttle_deg": [3.0, 5.0]}
    first = wait_terminal(client, client.post("/api/runs", json=doc).json()["id"], timeout_s=120.0)
    assert first["status"] == "succeeded", first["reason"]
    listing = client.get("/api/models", params={"run_id": first["id"]}).json()
    models = listing["items"]
    assert len(models) == 4 and listing["limit"] == 50 and listing["offset"] == 0  # SS and TF at 3 and 5 deg
    assert sorted((m["method"], m["throttle_deg"], m["speed_rpm"]) for m in models) == [
        ("ss", 3.0, 2000.0),
        ("ss", 5.0, 2000.0),
        ("tf", 3.0, 2000.0),
        ("tf", 5.0, 2000.0),
    ]
    tf_only = client.get("/api/models", params={"run_id": first["id"], "method": "tf"}).json()
    assert tf_only["total"] == 2 and {m["method"] for m in tf_only["items"]} == {"tf"}
    r = client.post("/api/runs", json={**doc, "model_ids": [m["id"] for m in models]})
    assert r.status_code == 201, r.text
    second = wait_terminal(client, r.json()["id"], timeout_s=120.0)
    assert second["status"] == "succeeded", second["reason"]
    points = second["summary"]["design"]["points"]
    assert [p["model_source"] for p in points] == ["stored models", "stored models"]
    assert [p["gains"] for p in points] == [p["gains"] for p in first["summary"]["design"]["points"]]
    assert client.get("/api/models", params={"run_id": second["id"]}).json()["total"] == 0
    # an unknown id is refused with the entry named, before anything runs
    bad = client.post("/api/runs", json={**doc, "model_ids": ["nope"]})
    assert bad.status_code == 422 and bad.json()["error"]["field"] == "model_ids.0"
