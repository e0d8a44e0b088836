"""What a new user meets first: /docs examples that work, one 422 code, helpful messages."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from server.routes.runs import RUN_EXAMPLES
from server.settings import Settings


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    """The server's default run-length cap (the shared fixture lowers it), so examples meet what users meet."""
    return Settings(data_dir=tmp_path / "data", max_workers=1)


def _error(resp, status: int) -> dict:
    assert resp.status_code == status, resp.text
    err: dict = resp.json()["error"]
    assert err["code"] == ("invalid" if status == 422 else err["code"])
    return err


def test_every_example_in_the_openapi_spec_is_accepted(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    examples = spec["paths"]["/api/runs"]["post"]["requestBody"]["content"]["application/json"]["examples"]
    assert set(examples) == set(RUN_EXAMPLES)
    kinds = set()
    for name, example in examples.items():
        resp = client.post("/api/runs", json=example["value"])
        assert resp.status_code == 201, f"{name}: {resp.text}"
        kinds.add(example["value"]["kind"])
        run_id = resp.json()["id"]
        stop = "stop" if example["value"]["kind"] == "live" else "cancel"
        client.post(f"/api/runs/{run_id}/{stop}")
    # every kind has an example, but one that needs a stored dataset first (POST /api/datasets; see README)
    assert kinds == set(spec["components"]["schemas"]["RunConfig"]["discriminator"]["mapping"]) - {"dataset_identification"}


def test_kind_is_required_in_the_published_schema(client: TestClient) -> None:
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    for ref in schemas["RunConfig"]["discriminator"]["mapping"].values():
        sub = schemas[ref.rsplit("/", 1)[-1]]
        assert "kind" in sub["required"], ref
        assert "default" not in sub["properties"]["kind"], ref


def test_unknown_kind_filter_is_a_422_like_an_unknown_status(client: TestClient) -> None:
    err = _error(client.get("/api/runs", params={"kind": "foo"}), 422)
    assert err["field"] == "kind" and "bench" in err["message"]
    assert _error(client.get("/api/runs", params={"status": "done"}), 422)["field"] == "status"
    assert client.get("/api/runs", params={"kind": "bench"}).status_code == 200


def test_a_number_as_a_string_is_refused(client: TestClient) -> None:
    err = _error(client.post("/api/runs", json={"kind": "bench", "duration_s": "5"}), 422)
    assert err["field"] == "duration_s" and "number" in err["message"]


def test_a_typo_suggests_the_field(client: TestClient) -> None:
    err = _error(client.post("/api/runs", json={"kind": "bench", "duraton_s": 5}), 422)
    assert err["field"] == "duraton_s" and "did you mean 'duration_s'" in err["message"]


def test_a_bad_step_says_it_wants_a_time_value_pair(client: TestClient) -> None:
    doc = {"kind": "bench", "throttle": {"type": "steps", "steps": [5]}}
    err = _error(client.post("/api/runs", json=doc), 422)
    assert err["field"] == "throttle.steps.0" and "[time_s, throttle_deg]" in err["message"]


def test_an_empty_body_says_it_is_empty(client: TestClient) -> None:
    for body in (b"", b"  "):
        err = _error(client.post("/api/runs", content=body, headers={"content-type": "application/json"}), 422)
        assert err["field"] == "<body>" and "empty" in err["message"]
    err = _error(client.post("/api/runs", json={}), 422)
    assert "empty" in err["message"]


def test_a_live_command_without_the_lease_header_says_the_header_is_missing(client: TestClient) -> None:
    run_id = client.post("/api/runs", json={"kind": "live"}).json()["id"]
    try:
        client.post(f"/api/runs/{run_id}/lease")  # somebody holds it
        err = _error(client.post(f"/api/runs/{run_id}/commands", json={"throttle_deg": 6}), 409)
        assert err["field"] == "X-Lease-Token" and "missing" in err["message"]
    finally:
        client.post(f"/api/runs/{run_id}/estop")


def test_bench_summary_is_typed_with_integer_counts(client: TestClient) -> None:
    from engine_core.summaries import BenchSummary
    from tests.server.conftest import wait_terminal

    run_id = client.post("/api/runs", json={"kind": "bench", "duration_s": 0.5}).json()["id"]
    summary = wait_terminal(client, run_id)["summary"]
    assert summary["n_samples"] == 500 and isinstance(summary["n_samples"], int)
    assert BenchSummary.model_validate(summary).duration_s == 0.5
    spec = client.get("/openapi.json").json()["components"]["schemas"]
    assert "BenchSummary" in spec and spec["BenchSummary"]["properties"]["n_samples"]["type"] == "integer"


def test_study_summaries_are_published_in_openapi(client: TestClient) -> None:
    """The typed study summaries are part of the run schema, with their nested parts."""
    spec = client.get("/openapi.json").json()["components"]["schemas"]
    refs = {s.get("$ref", "").rsplit("/", 1)[-1] for s in spec["RunPublic"]["properties"]["summary"]["anyOf"]}
    assert {
        "BenchSummary",
        "LiveSummary",
        "IdentificationSummary",
        "ValidationSummary",
        "CruiseSummary",
        "PaperSummary",
        "SweepSummary",
    } <= refs
    assert spec["MethodFit"]["properties"]["input_delay_samples"]["anyOf"][0]["type"] == "integer"
    assert spec["LoopRmse"]["required"] == ["rmse_nm", "diverged", "oscillating"]


def test_typos_in_any_json_body_suggest_the_field_of_that_body(client: TestClient) -> None:
    """Found in review: only run documents suggested a field; the tuner, a relabel and a live command said only
    "Extra inputs are not permitted".  A text over its length said "at most 200 items"."""
    rid = client.post("/api/runs", json={"kind": "bench", "duration_s": 0.5}).json()["id"]
    err = _error(client.patch(f"/api/runs/{rid}", json={"lable": "x"}), 422)
    assert err["field"] == "lable" and "did you mean 'label'?" in err["message"]
    err = _error(client.post("/api/tuner", json={"model_id": "m", "ms_targt": 1.5}), 422)
    assert err["field"] == "ms_targt" and "did you mean 'ms_target'?" in err["message"]
    err = _error(client.post("/api/tuner", json={"model_id": "m", "shaft": {"inertia": 0.1}}), 422)
    assert err["field"] == "shaft.inertia" and "did you mean 'inertia_kgm2'?" in err["message"]
    err = _error(client.patch(f"/api/runs/{rid}", json={"label": "x" * 500}), 422)
    assert err["field"] == "label" and err["message"] == "at most 200 characters, not 500"
    # a 404 for an id sent in the body names that body field
    assert _error(client.post("/api/tuner", json={"model_id": "nope"}), 404)["field"] == "model_id"
    assert _error(client.post("/api/datasets/from-run", json={"run_id": "nope"}), 404)["field"] == "run_id"


def test_a_time_outside_the_calendar_in_utc_is_a_422(client: TestClient) -> None:
    """Found in the security review: a time whose UTC form is past year 9999 reached the database's conversion (500)."""
    for params in ({"created_after": "9999-12-31T23:59:59-23:59"}, {"created_before": "0001-01-01T00:00:00+23:59"}):
        err = _error(client.get("/api/runs", params=params), 422)
        assert err["field"] == next(iter(params)) and "outside the years 1-9999" in err["message"]
    assert _error(client.get("/api/audit", params={"after": "9999-12-31T23:59:59-23:59"}), 422)["field"] == "after"
