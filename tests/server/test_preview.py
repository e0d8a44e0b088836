"""POST /api/preview returns the very input signals a run will use."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from engine_core.config import IdentificationConfig
from engine_core.identification.experiment import default_amplitude_deg


def test_identification_preview_is_eq18_with_the_automatic_amplitude(client: TestClient) -> None:
    doc = {"kind": "identification", "throttle_deg": 8, "excitation": {"start_hz": 0.1, "end_hz": 10, "duration_s": 4}}
    body = client.post("/api/preview", json=doc).json()
    assert body["automatic_amplitude"] is True
    # oracle: the engine's own choice for this operating point (±12 Nm from the static gain)
    assert body["amplitude_deg"] == pytest.approx(
        default_amplitude_deg(IdentificationConfig(**{k: v for k, v in doc.items() if k != "kind"}))
    )
    t = np.asarray(body["time_s"])
    u = np.asarray(body["channels"]["throttle_cmd_deg"])
    assert len(t) <= 4000 and t[-1] == pytest.approx(4.0, abs=0.01)
    # min/max decimation keeps the envelope: offset ± A
    assert u.max() == pytest.approx(8 + body["amplitude_deg"], abs=1e-3) and u.min() == pytest.approx(
        8 - body["amplitude_deg"], abs=1e-3
    )
    # Eq. 18 at t = 0: u = A cos(0) + offset
    assert u[0] == pytest.approx(8 + body["amplitude_deg"], abs=1e-9)


def test_given_amplitude_and_bench_and_cruise_previews(client: TestClient) -> None:
    body = client.post(
        "/api/preview", json={"kind": "identification", "excitation": {"amplitude_deg": 0.7, "duration_s": 2}}
    ).json()
    assert body["amplitude_deg"] == 0.7 and body["automatic_amplitude"] is False
    bench = {"kind": "bench", "duration_s": 3, "throttle": {"type": "steps", "initial_deg": 5, "steps": [[1, 10], [2, 3]]}}
    u = client.post("/api/preview", json=bench).json()["channels"]["throttle_cmd_deg"]
    assert (min(u), max(u)) == (3.0, 10.0) and u[0] == 5.0 and u[-1] == 3.0
    cruise = client.post("/api/preview", json={"kind": "cruise", "duration_s": 20}).json()
    load = cruise["channels"]["load_torque_nm"]
    assert min(load) == pytest.approx(10.0) and max(load) == pytest.approx(70.0)  # the paper's ramp up, 10 -> 70 Nm
    assert cruise["units"] == {"load_torque_nm": "Nm"}


def test_preview_of_a_kind_without_inputs_or_a_bad_document_is_a_422(client: TestClient) -> None:
    err = client.post("/api/preview", json={"kind": "validation"}).json()["error"]
    assert err["code"] == "invalid" and err["field"] == "kind"
    err = client.post("/api/preview", json={"kind": "bench", "throttle": {"type": "chirp", "end_hz": 900}}).json()["error"]
    assert err["field"] == "throttle.end_hz"
