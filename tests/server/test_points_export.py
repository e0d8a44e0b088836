"""The stationary-point table of a sequence run exported as CSV and Parquet.

Oracles: the run's own summary (every value round-trips to 9 significant digits, the CSV's
``%.9g``; Parquet keeps float64 exactly) and the settle condition (each point is recorded
after the speed stayed within ±5 rpm of its setpoint for 0.5 s, so its mean speed is within
5 rpm of the setpoint).  A run of a kind that records no points is a 409 ``wrong_kind``; a live
session still running is a 409 naming ``status``."""

from __future__ import annotations

import csv
import io
import json

import pyarrow.parquet as pq
import pytest
from fastapi.testclient import TestClient

from tests.server.conftest import wait_terminal

SETPOINTS_RPM = (1500.0, 2000.0, 2500.0)
STEPS = [
    {
        "label": f'{n:.0f} rpm, "sweep"',  # a comma and quotes: the CSV must quote the label
        "dyno_mode": "speed",
        "setpoint_rpm": n,
        "throttle_deg": 8.0,
        "ramps": {"speed_rpm_per_s": 1000.0},
        "settle": {"band_rpm": 5.0, "hold_s": 0.5, "timeout_s": 10.0},
        "dwell_s": 1.5,
        "record_s": 1.0,
    }
    for n in SETPOINTS_RPM
]


@pytest.fixture
def sequence_run(client: TestClient) -> dict:
    rid = client.post("/api/runs", json={"kind": "sequence", "seed": 3, "max_duration_s": 60.0, "sequence": STEPS}).json()["id"]
    run = wait_terminal(client, rid, timeout_s=60)
    assert run["status"] == "succeeded", run["reason"]
    return run


def test_points_csv_is_the_summary_table_with_units(client: TestClient, sequence_run: dict) -> None:
    rid, points = sequence_run["id"], sequence_run["summary"]["stationary_points"]
    res = client.get(f"/api/runs/{rid}/points.csv")
    assert res.status_code == 200, res.text
    assert res.headers["content-type"].startswith("text/csv")
    assert f'filename="enginebench-sequence-{rid}-points.csv"' in res.headers["content-disposition"]
    rows = list(csv.reader(io.StringIO(res.text)))
    head, body = rows[0], rows[1:]
    assert head[:4] == ["step", "label", "t0_s [s]", "t1_s [s]"]
    assert "speed_rpm_mean [rpm]" in head and "speed_rpm_std [rpm]" in head and "engine_torque_nm_mean [Nm]" in head
    assert len(body) == len(points) == len(SETPOINTS_RPM)
    col = {h.split(" [")[0]: i for i, h in enumerate(head)}
    for row, p, sp in zip(body, points, SETPOINTS_RPM, strict=True):
        assert int(row[col["step"]]) == p["step"] and row[col["label"]] == p["label"]
        assert float(row[col["t1_s"]]) - float(row[col["t0_s"]]) == pytest.approx(1.0, abs=2e-3)  # record_s, to a sample
        for ch in p["mean"]:
            assert float(row[col[f"{ch}_mean"]]) == pytest.approx(p["mean"][ch], rel=1e-8, abs=1e-12), ch
            assert float(row[col[f"{ch}_std"]]) == pytest.approx(p["std"][ch], rel=1e-8, abs=1e-12), ch
        assert abs(float(row[col["speed_rpm_mean"]]) - sp) <= 5.0


def test_points_parquet_keeps_values_exactly_and_units_as_metadata(client: TestClient, sequence_run: dict) -> None:
    rid, points = sequence_run["id"], sequence_run["summary"]["stationary_points"]
    res = client.get(f"/api/runs/{rid}/points.parquet")
    assert res.status_code == 200, res.text
    table = pq.read_table(io.BytesIO(res.content))
    assert table.column("step").to_pylist() == [1, 2, 3]
    assert table.column("speed_rpm_mean").to_pylist() == [p["mean"]["speed_rpm"] for p in points]
    assert table.schema.field("speed_rpm_std").metadata[b"unit"] == b"rpm"
    assert json.loads(table.schema.metadata[b"enginebench.units"])["t0_s"] == "s"
    assert table.schema.metadata[b"enginebench.run_id"].decode() == rid


def test_points_export_refuses_runs_without_points_and_active_runs(client: TestClient) -> None:
    bench = client.post("/api/runs", json={"kind": "bench", "duration_s": 0.5}).json()["id"]
    assert wait_terminal(client, bench)["status"] == "succeeded"
    res = client.get(f"/api/runs/{bench}/points.csv")
    assert res.status_code == 409 and res.json()["error"]["code"] == "wrong_kind", res.text
    live = client.post("/api/runs", json={"kind": "live", "max_duration_s": 30.0}).json()["id"]
    try:
        res = client.get(f"/api/runs/{live}/points.parquet")
        assert res.status_code == 409 and res.json()["error"]["field"] == "status", res.text
    finally:
        client.post(f"/api/runs/{live}/stop")
        wait_terminal(client, live)
    assert client.get("/api/runs/nope/points.csv").status_code == 404
