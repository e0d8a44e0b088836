"""``/api/datasets`` over REST: bad files refused with the field and nothing stored; known-truth
records uploaded and identified; the round trip run -> export -> upload -> identify; exports read back."""

from __future__ import annotations

import io
import json
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.io
import scipy.signal
from fastapi.testclient import TestClient

from engine_core.identification import fit_percent
from server.app import create_app
from server.db import DatasetRow
from server.settings import Settings
from tests.server.conftest import wait_for, wait_terminal

MAX_DATASET_BYTES = 6_000_000  # above the 12 s round-trip run as CSV (about 3 MB)
DT_S = 0.01
DELAY = 4
TRUE_POLES = (0.9, 0.7)


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[TestClient, Path]]:
    data = tmp_path_factory.mktemp("datasets-data")
    settings = Settings(data_dir=data, max_workers=1, warm_up=True, max_run_duration_s=120.0, max_dataset_bytes=MAX_DATASET_BYTES)
    with TestClient(create_app(settings)) as c:
        wait_for(lambda: c.get("/api/health").json()["workers_ready"], timeout_s=60, what="workers")
        yield c, settings.datasets_dir


def _csv(columns: dict[str, np.ndarray], units: dict[str, str] | None = None) -> bytes:
    units = units or {}
    head = ",".join(f"{n} [{units[n]}]" if n in units else n for n in columns)
    buf = io.StringIO()
    np.savetxt(buf, np.column_stack(list(columns.values())), delimiter=",", fmt="%.17g")
    return (head + "\n" + buf.getvalue()).encode()


def _upload(client: TestClient, name: str, body: bytes, **form: Any) -> Any:
    data = {k: (json.dumps(v) if isinstance(v, dict) else str(v)) for k, v in form.items()}
    return client.post("/api/datasets", files={"file": (name, body, "application/octet-stream")}, data=data)


def _identify(client: TestClient, dataset_id: str, **doc: Any) -> dict[str, Any]:
    r = client.post("/api/runs", json={"kind": "dataset_identification", "dataset_id": dataset_id, **doc})
    assert r.status_code == 201, r.text
    run = wait_terminal(client, r.json()["id"], timeout_s=120)
    assert run["status"] == "succeeded", run["reason"]
    return run


def _second_order(u: np.ndarray) -> np.ndarray:
    """Known truth: poles 0.9 and 0.7, unit DC gain, input delay DELAY samples."""
    b = np.concatenate([np.zeros(DELAY), [0.01, 0.015, 0.005]])
    return np.asarray(scipy.signal.lfilter(b, np.poly(TRUE_POLES), u))


def _steps(rng: np.random.Generator, n_levels: int, hold: int) -> np.ndarray:
    return np.repeat(rng.uniform(-1.0, 1.0, n_levels), hold)


GOOD_T = np.arange(50) * DT_S
GOOD_U = np.sin(np.arange(50) / 3.0)

BAD_FILES = [
    # (file name, body, form fields, expected field, words the message must contain)
    ("log.xlsx", b"PK\x03\x04", {}, "file", "unknown file type '.xlsx'"),
    ("ragged.csv", b"time_s,u\n0,1\n0.01,2,3\n", {}, "file", "not a CSV table"),
    ("junk.parquet", b"this is not parquet at all", {}, "file", "not a Parquet table"),
    ("junk.mf4", b"MDF     4.10    garbage" * 10, {}, "file", "not an MDF4 file"),
    ("text.csv", b"time,comment\nmonday,ok\ntuesday,fine\n", {}, "file", "no numeric columns"),
    ("onlytime.csv", _csv({"time_s": GOOD_T}), {}, "file", "no numeric columns besides the time column"),
    (
        "back.csv",
        _csv({"time_s": np.r_[GOOD_T[:10], GOOD_T[8], GOOD_T[11:]], "u": GOOD_U}),
        {},
        "time_s",
        "row 10 (t = 0.08 s) does not come after row 9",
    ),
    ("gap.csv", _csv({"time_s": np.r_[GOOD_T[:20], GOOD_T[25:]], "u": GOOD_U[:45]}), {}, "time_s", "gap(s) in the time grid"),
    (
        "nan.csv",
        b"time_s,u\n" + b"".join(f"{k * DT_S:g},{'' if k == 7 else k}\n".encode() for k in range(30)),
        {},
        "u",
        "first at row 7 (t = 0.07 s)",
    ),
    (
        "badcell.csv",  # one typo in a numeric column: refused naming the column, the file's row and the value
        b"time_s,u,y\n" + b"".join(f"{k * DT_S:g},{'n/a?' if k == 12 else k},{k}\n".encode() for k in range(30)),
        {},
        "u",
        "non-numeric value 'n/a?' in row 14 of the file (the header is row 1)",
    ),
    ("notime.csv", _csv({"u": GOOD_U, "y": GOOD_U}), {}, "mapping.time", "no time column"),
    (
        "twice.csv",
        _csv({"time_s": GOOD_T, "u": GOOD_U, "y": GOOD_U}),
        {"mapping": {"input": "u", "output": "u"}},
        "mapping.output",
        "already mapped as input",
    ),
    (
        "missing.csv",
        _csv({"time_s": GOOD_T, "u": GOOD_U}),
        {"mapping": {"input": "u", "output": "torque"}},
        "mapping.output",
        "no column 'torque'",
    ),
    (
        "big.csv",
        b"time_s,u\n" + b"0.0,1.0\n" * (MAX_DATASET_BYTES // 8 + 10),
        {},
        "file",
        f"size limit of {MAX_DATASET_BYTES} bytes",
    ),
]


@pytest.mark.parametrize(("name", "body", "form", "field", "words"), BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_bad_file_is_refused_naming_the_problem_and_nothing_is_stored(
    api: tuple[TestClient, Path], name: str, body: bytes, form: dict[str, Any], field: str, words: str
) -> None:
    client, directory = api
    before = client.get("/api/datasets").json()["total"]
    r = _upload(client, name, body, **form)
    assert r.status_code == 422, r.text
    err = r.json()["error"]
    assert set(err) == {"status", "code", "message", "field"} and err["status"] == 422
    assert err["field"] == field
    assert words in err["message"]
    assert client.get("/api/datasets").json()["total"] == before
    assert not [p for p in directory.iterdir() if p.name.startswith(".upload")]


def test_csv_units_from_header_and_from_upload_and_provenance(api: tuple[TestClient, Path]) -> None:
    client, _ = api
    body = _csv({"time_s": GOOD_T, "throttle_deg": GOOD_U, "torque": GOOD_U}, {"time_s": "s", "throttle_deg": "deg"})
    r = _upload(client, "bench log.csv", body, units={"torque": "Nm"}, notes="cell 3")
    assert r.status_code == 201, r.text
    d = r.json()
    import hashlib

    assert d["sha256"] == hashlib.sha256(body).hexdigest() and d["size_bytes"] == len(body)
    assert d["file_name"] == "bench log.csv" and d["name"] == "bench log" and d["notes"] == "cell 3"
    assert {c["name"]: c["unit"] for c in d["channels"]} == {"time_s": "s", "throttle_deg": "deg", "torque": "Nm"}
    assert d["n_samples"] == 50 and d["dt_s"] == pytest.approx(DT_S, rel=1e-9) and not d["mapped"]
    # map later; a run on an unmapped dataset is refused up front
    r = client.post("/api/runs", json={"kind": "dataset_identification", "dataset_id": d["id"]})
    assert r.status_code == 422 and r.json()["error"]["field"] == "mapping"
    r = client.patch(f"/api/datasets/{d['id']}", json={"mapping": {"input": "throttle_deg", "output": "throttle_deg"}})
    assert r.status_code == 422 and r.json()["error"]["field"] == "mapping.output"
    r = client.patch(f"/api/datasets/{d['id']}", json={"mapping": {"input": "throttle_deg", "output": "torque"}})
    assert r.status_code == 200 and r.json()["mapped"]
    r = client.post("/api/runs", json={"kind": "dataset_identification", "dataset_id": d["id"], "dataset_file": "/etc/passwd"})
    assert r.status_code == 422 and r.json()["error"]["field"] == "dataset_file"
    r = client.post("/api/runs", json={"kind": "dataset_identification", "dataset_id": "nope"})
    assert r.status_code == 422 and r.json()["error"]["field"] == "dataset_id"


@pytest.mark.parametrize(
    ("ranges", "field", "value"),
    [
        ({"validation_range": {"start_s": 0.3, "end_s": 2.0}}, "preprocessing.validation_range", "end_s = 2 s"),
        ({"estimation_range": {"start_s": 0.6, "end_s": 0.9}}, "preprocessing.estimation_range", "start_s = 0.6 s"),
    ],
    ids=["validation_end_after_the_record", "estimation_start_after_the_record"],
)
def test_a_range_outside_the_record_is_a_422_naming_field_and_span(
    api: tuple[TestClient, Path], ranges: dict[str, Any], field: str, value: str
) -> None:
    """The record spans 0 to 0.49 s (50 samples at 100 Hz): a range reaching beyond it is refused, not clipped."""
    client, _ = api
    body = _csv({"time_s": GOOD_T, "u": GOOD_U, "y": GOOD_U})
    d = _upload(client, "short.csv", body, mapping={"input": "u", "output": "y"}).json()
    doc = {"kind": "dataset_identification", "dataset_id": d["id"], "methods": ["ss"], "preprocessing": ranges}
    r = client.post("/api/runs", json=doc)
    assert r.status_code == 422, r.text
    err = r.json()["error"]
    assert err["code"] == "invalid" and err["field"] == field
    assert value in err["message"] and "spans 0 to 0.49 s" in err["message"]


def test_mdf4_channels_of_different_rates_are_resampled_and_the_upload_says_so(
    api: tuple[TestClient, Path], tmp_path: Path
) -> None:
    from asammdf import MDF, Signal

    client, _ = api
    t_fast, t_slow = np.arange(1000) * 1e-3, np.arange(100) * 1e-2
    mdf = MDF(version="4.10")
    mdf.append([Signal(np.sin(2 * np.pi * t_fast), t_fast, name="throttle_deg", unit="deg")])
    mdf.append([Signal(3.0 * t_slow, t_slow, name="torque_nm", unit="Nm")])  # a ramp: interpolation is exact
    path = tmp_path / "bench.mf4"
    mdf.save(path, overwrite=True)
    r = _upload(client, "bench.mf4", path.read_bytes())
    assert r.status_code == 201, r.text
    d = r.json()
    assert any("resampled" in n and "1000 Hz" in n for n in d["import_notes"]), d["import_notes"]
    assert d["dt_s"] == pytest.approx(1e-3) and d["n_samples"] == 991  # 0 .. 0.99 s, the span both cover
    exported = client.get(f"/api/datasets/{d['id']}/export.mat")
    mat = scipy.io.loadmat(io.BytesIO(exported.content))
    np.testing.assert_allclose(mat["torque_nm"][:, 0], 3.0 * mat["time_s"][:, 0], atol=1e-12)  # linear interpolation of a ramp


def test_known_truth_second_order_with_delay(api: tuple[TestClient, Path]) -> None:
    """Poles, delay and fit ceiling of a known 2nd-order system with a 4-sample delay, 0.2 % noise."""
    client, _ = api
    rng = np.random.default_rng(11)
    u = _steps(rng, 400, 8)
    y_true = _second_order(u)
    y = y_true + 0.002 * rng.standard_normal(u.size)
    t = np.arange(u.size) * DT_S
    r = _upload(
        client,
        "truth.csv",
        _csv({"time_s": t, "throttle_deg": u + 5.0, "torque_nm": y + 50.0}),
        mapping={"input": "throttle_deg", "output": "torque_nm"},
    )
    assert r.status_code == 201, r.text
    run = _identify(client, r.json()["id"], methods=["ss"])
    s = run["summary"]
    assert s["input_delay_samples"] == DELAY and s["rate_change"] is None
    sel = s["order_selection"]["ss"]
    assert sel["suggested_order"] == 2  # the true order is the smallest within 0.5 % of the best
    ss = s["methods"]["ss"]
    poles = sorted((p[0] for p in ss["poles"] if abs(p[0]) > 1e-6), reverse=True)
    np.testing.assert_allclose(poles, TRUE_POLES, rtol=0.01)  # 1 %
    # fit ceiling: the true system, scored like the model (validation range after the same warm-up)
    n_val = run["n_samples"]
    ceiling = fit_percent(y[-n_val:], y_true[-n_val:])
    assert ss["fit_percent_validation"] > ceiling - 0.5
    assert run["models"][0]["method"] == "ss"
    listed = client.get("/api/models", params={"run_id": run["id"]}).json()["items"][0]  # what the pickers show
    assert listed["source"] == "dataset" and listed["order"] == 2
    assert listed["fit_percent"] == pytest.approx(ss["fit_percent_validation"])
    assert run["models"][0]["source"] == "dataset" and run["models"][0]["fit_percent"] == pytest.approx(listed["fit_percent"])
    model = client.get(f"/api/models/{run['models'][0]['id']}").json()["data"]
    assert model["source"] == {"kind": "dataset", "dataset_id": r.json()["id"]}
    assert model["preprocessing"]["steps"][0].startswith("dataset at 100 Hz")
    # the stored config never shows the server's file path, and a rerun fits the same record again
    assert "dataset_file" not in run["config"] and run["config"]["dataset_id"] == r.json()["id"]
    again = client.post(f"/api/runs/{run['id']}/rerun")
    assert again.status_code == 201, again.text
    rerun = wait_terminal(client, again.json()["id"], timeout_s=120)
    assert rerun["status"] == "succeeded" and rerun["rerun_of"] == run["id"], rerun["reason"]
    assert rerun["summary"]["methods"]["ss"]["fit_percent_validation"] == ss["fit_percent_validation"]  # same data, same fit


def test_known_truth_hammerstein_wiener_with_dead_zone_and_saturation(api: tuple[TestClient, Path]) -> None:
    client, _ = api
    rng = np.random.default_rng(12)
    u = _steps(rng, 500, 8) * 2.0
    dead = np.sign(u) * np.maximum(np.abs(u) - 0.3, 0.0)  # dead zone of +-0.3
    lin = np.asarray(scipy.signal.lfilter([0.0, 0.2], [1.0, -0.8], dead))  # pole 0.8, DC gain 1, delay 1
    y_true = np.clip(lin, -1.0, 1.0)  # output saturation at +-1
    y = y_true + 0.005 * rng.standard_normal(u.size)
    t = np.arange(u.size) * DT_S
    r = _upload(client, "hw.parquet", _parquet({"time_s": t, "u": u, "y": y}), mapping={"input": "u", "output": "y"})
    assert r.status_code == 201, r.text
    run = _identify(client, r.json()["id"], methods=["hw", "ss"], ss_order=1, nk=1)
    hw, ss = run["summary"]["methods"]["hw"], run["summary"]["methods"]["ss"]
    n_val = run["n_samples"]
    ceiling = fit_percent(y[-n_val:], y_true[-n_val:])
    assert hw["fit_percent_validation"] > ceiling - 3.0  # within 3 points of the noise ceiling
    assert hw["fit_percent_validation"] > ss["fit_percent_validation"] + 3.0  # the nonlinearity matters


def _parquet(columns: dict[str, np.ndarray]) -> bytes:
    import pyarrow as pa
    import pyarrow.parquet as pq

    sink = io.BytesIO()
    pq.write_table(pa.table(columns), sink)
    return sink.getvalue()


def test_round_trip_run_export_upload_identify_gives_the_same_fit(api: tuple[TestClient, Path]) -> None:
    """A simulated run identified directly (run -> dataset) and through its CSV, Parquet and MDF4 exports."""
    client, _ = api
    doc = {
        "kind": "bench",
        "duration_s": 12,
        "seed": 3,
        "noise": {"speed_noise_rpm": 0.5},
        "throttle": {
            "type": "chirp",
            "offset_deg": 5,
            "amplitude_deg": 1,
            "start_hz": 0.2,
            "end_hz": 8,
            "duration_s": 10,
            "start_s": 1,
        },
    }
    run_id = client.post("/api/runs", json=doc).json()["id"]
    assert wait_terminal(client, run_id)["status"] == "succeeded"
    direct = client.post("/api/datasets/from-run", json={"run_id": run_id})
    assert direct.status_code == 201, direct.text
    ident: dict[str, Any] = {
        "methods": ["ss"],
        "ss_order": 2,
        "nk": "auto",
        "mapping": {"input": "throttle_command_deg", "output": "engine_torque_nm"},
        "preprocessing": {
            "estimation_range": {"start_s": 0.5, "end_s": 8.0},
            "validation_range": {"start_s": 8.0, "end_s": 11.9},
            "resample_to_hz": 200,
        },
    }
    fits = {"direct": _identify(client, direct.json()["id"], **ident)["summary"]["methods"]["ss"]["fit_percent_validation"]}
    for fmt in ("csv", "parquet", "mf4"):
        body = client.get(f"/api/runs/{run_id}/export.{fmt}").content
        up = _upload(client, f"run.{fmt}", body)
        assert up.status_code == 201, up.text
        units = {c["name"]: c["unit"] for c in up.json()["channels"]}
        assert units["engine_torque_nm"] == "Nm" and units["throttle_command_deg"] == "deg"
        fits[fmt] = _identify(client, up.json()["id"], **ident)["summary"]["methods"]["ss"]["fit_percent_validation"]
    assert fits["direct"] > 90.0
    for fmt in ("csv", "parquet", "mf4"):
        assert fits[fmt] == pytest.approx(fits["direct"], abs=0.1), fits


def test_run_and_dataset_exports_read_back_with_units_and_metadata(api: tuple[TestClient, Path], tmp_path: Path) -> None:
    from asammdf import MDF

    from engine_core.datasets.readers import mf4_metadata

    client, _ = api
    run_id = client.post("/api/runs", json={"kind": "bench", "duration_s": 0.5, "label": "export me"}).json()["id"]
    assert wait_terminal(client, run_id)["status"] == "succeeded"
    path = tmp_path / "run.mf4"
    path.write_bytes(client.get(f"/api/runs/{run_id}/export.mf4").content)
    mdf = MDF(path)
    speed = mdf.get("speed_rpm")
    assert speed.unit == "rpm" and speed.samples.size == 500
    mdf.close()
    meta = json.loads(mf4_metadata(path))
    assert meta["run_id"] == run_id and meta["config"]["label"] == "export me"
    mat = scipy.io.loadmat(io.BytesIO(client.get(f"/api/runs/{run_id}/export.mat").content))
    assert mat["speed_rpm"].shape == (500, 1) and str(mat["units"]["speed_rpm"][0, 0][0]) == "rpm"
    assert json.loads(str(mat["metadata"][0]))["kind"] == "bench"


def test_the_dataset_list_pages_by_keyset_cursor_as_the_run_list_does(client: TestClient) -> None:
    """On both back ends: the cursor walk equals the offset list (newest first, ties broken by id), with the run list's 422s."""
    ids = [_upload(client, f"d{k}.csv", _csv({"time_s": GOOD_T, "u": GOOD_U})).json()["id"] for k in range(5)]
    tie = datetime(2026, 1, 2, 3, 4, 5, 678901, tzinfo=UTC)

    def same_time(session: Any) -> None:  # two datasets made in the same instant: the id decides their order
        for dataset_id in ids[1:3]:
            row = session.get(DatasetRow, dataset_id)
            row.created_at = tie
            session.add(row)

    client.app.state.service.db.write(same_time)  # type: ignore[attr-defined]
    seen: list[str] = []
    cursor = None
    while True:
        page = client.get("/api/datasets", params={"limit": 2, **({"cursor": cursor} if cursor else {})})
        assert page.status_code == 200, page.text
        body = page.json()
        seen += [d["id"] for d in body["items"]]
        assert body["has_more"] == (body["next_cursor"] is not None) and body["total"] == 5 and body["limit"] == 2
        if not body["has_more"]:
            break
        cursor = body["next_cursor"]
    by_offset = [d["id"] for d in client.get("/api/datasets", params={"limit": 50}).json()["items"]]
    assert seen == by_offset and sorted(seen) == sorted(ids)
    assert by_offset[-2:] == sorted(ids[1:3], reverse=True)  # the oldest pair, id descending as the run list's ties
    both = client.get("/api/datasets", params={"cursor": cursor, "offset": 2})
    assert both.status_code == 422 and both.json()["error"]["field"] == "cursor"
    bad = client.get("/api/datasets", params={"cursor": "not-a-cursor"})
    assert bad.status_code == 422 and bad.json()["error"]["field"] == "cursor", bad.text


def test_dataset_signals_take_a_channels_filter_as_a_runs_do(client: TestClient) -> None:
    y = np.cos(np.arange(50) / 5.0)
    body = _csv({"time_s": GOOD_T, "u": GOOD_U, "y": y}, units={"u": "V", "y": "Nm"})
    dataset_id = _upload(client, "uy.csv", body).json()["id"]
    every = client.get(f"/api/datasets/{dataset_id}/signals").json()
    assert set(every["channels"]) == {"u", "y"}
    r = client.get(f"/api/datasets/{dataset_id}/signals", params={"channels": " y ,time_s"})
    assert r.status_code == 200, r.text
    only = r.json()
    assert list(only["channels"]) == ["y"] and only["t"] == every["t"] and only["channels"]["y"] == every["channels"]["y"]
    assert only["units"]["y"] == "Nm" and "u" not in only["units"]
    bad = client.get(f"/api/datasets/{dataset_id}/signals", params={"channels": "y,torque"})
    assert bad.status_code == 422, bad.text
    assert bad.json()["error"]["field"] == "channels" and bad.json()["error"]["message"] == (
        "unknown channel(s) torque; this dataset has: u, y"
    )
    none = client.get(f"/api/datasets/{dataset_id}/signals", params={"channels": ","})
    assert none.status_code == 422 and none.json()["error"]["field"] == "channels", none.text


def test_a_dataset_from_an_identification_run_leaves_out_its_partial_model_channels(client: TestClient) -> None:
    """Found in review: from-run refused the server's own identification runs (their model simulations are NaN
    outside the validation records) and answered a validation run with "2 gap(s) in the time grid"."""
    rid = client.post("/api/runs", json={"kind": "identification", "methods": ["ss"]}).json()["id"]
    assert wait_terminal(client, rid, timeout_s=120.0)["status"] == "succeeded"
    stored = client.get(f"/api/runs/{rid}/signals", params={"max_points": 1_000_000}).json()["channels"]
    partial = sorted(k for k, v in stored.items() if any(x is None for x in v))
    assert partial, "the oracle needs a channel that is not finite throughout"
    r = client.post("/api/datasets/from-run", json={"run_id": rid})
    assert r.status_code == 201, r.text
    names = {c["name"] for c in r.json()["channels"]}
    assert not names & set(partial) and {"throttle_command_deg", "engine_torque_nm"} <= names
    assert any(", ".join(partial) in note for note in r.json()["import_notes"]), r.json()["import_notes"]
    val = client.post("/api/runs", json={"kind": "validation", "methods": ["ss"]}).json()["id"]
    assert wait_terminal(client, val, timeout_s=120.0)["status"] == "succeeded"
    refused = client.post("/api/datasets/from-run", json={"run_id": val})
    assert refused.status_code == 422 and refused.json()["error"]["field"] == "run_id"
    assert "validation run" in refused.json()["error"]["message"]
