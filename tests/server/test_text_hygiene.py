"""Issue 13: invisible and control characters are refused (422 naming the field) in single-line text.

File names, CSV headers and MDF4 channel names, dataset names, channel mappings and run labels:
a bidi override (U+202A-U+202E, U+2066-U+2069), a zero-width character (U+200B-U+200D, U+FEFF)
or a C0/C1 control character is refused, and nothing is stored.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from engine_core import write_mf4
from server.app import create_app
from server.settings import Settings

GOOD_CSV = "time_s,torque_nm [Nm]\n" + "".join(f"{i * 0.01:.2f},{i % 5}\n" for i in range(50))


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    settings = Settings(data_dir=tmp_path_factory.mktemp("text"), max_workers=1, warm_up=False)
    with TestClient(create_app(settings)) as c:
        yield c


def _upload(c: TestClient, file_name: str, body: bytes, **form: str) -> Any:
    return c.post("/api/datasets", files={"file": (file_name, body, "application/octet-stream")}, data=form)


def _refused(r: Any, field: str, code_point: int) -> None:
    assert r.status_code == 422, r.text
    err = r.json()["error"]
    assert err["field"] == field, err
    assert f"U+{code_point:04X}" in err["message"], err


@pytest.mark.parametrize("code_point", [0x202E, 0x2066, 0x200B, 0xFEFF, 0x1B, 0x85])
def test_upload_file_name_with_an_invisible_character_is_refused(client: TestClient, code_point: int) -> None:
    before = client.get("/api/datasets").json()["total"]
    _refused(_upload(client, f"run_{chr(code_point)}vsc.csv", GOOD_CSV.encode()), "file_name", code_point)
    assert client.get("/api/datasets").json()["total"] == before


@pytest.mark.parametrize("code_point", [0x202D, 0x2069, 0x200D, 0x07, 0x9B])
def test_csv_header_with_an_invisible_or_control_character_is_refused(client: TestClient, code_point: int) -> None:
    body = GOOD_CSV.replace("torque_nm", f"torque{chr(code_point)}_nm", 1).encode()
    r = _upload(client, "header.csv", body)
    _refused(r, "channels", code_point)
    assert "column 2" in r.json()["error"]["message"]


def test_unit_and_mdf4_channel_names_are_checked_too(client: TestClient, tmp_path: Path) -> None:
    r = _upload(client, "unit.csv", GOOD_CSV.replace("[Nm]", "[N\u202em]").encode())
    _refused(r, "units", 0x202E)
    t = np.arange(50) * 0.01
    path = tmp_path / "x.mf4"
    write_mf4(path, {"time_s": t, "speed\u200brpm": t}, {}, json.dumps({}))
    _refused(_upload(client, "x.mf4", path.read_bytes()), "channels", 0x200B)


def test_names_mappings_and_labels_refuse_them(client: TestClient) -> None:
    r = _upload(client, "good.csv", GOOD_CSV.encode())
    assert r.status_code == 201, r.text
    dataset_id = r.json()["id"]
    _refused(client.patch(f"/api/datasets/{dataset_id}", json={"name": "a\u202eb"}), "name", 0x202E)
    _refused(_upload(client, "good.csv", GOOD_CSV.encode(), name="x\ufeff"), "name", 0xFEFF)
    mapping = {"time": "time_s", "input": "torque\u200c_nm", "output": "torque_nm"}
    r = client.patch(f"/api/datasets/{dataset_id}", json={"mapping": mapping})
    assert r.status_code == 422 and r.json()["error"]["field"] == "mapping.input", r.text
    _refused(client.post("/api/runs", json={"kind": "bench", "duration_s": 1.0, "label": "ok\u2067"}), "label", 0x2067)
    assert client.get(f"/api/datasets/{dataset_id}").json()["name"] == "good"  # unchanged by the refusals
    # ordinary Unicode stays accepted
    ok = client.patch(f"/api/datasets/{dataset_id}", json={"name": "Drehmoment µ N·m ✓"})
    assert ok.status_code == 200 and ok.json()["name"] == "Drehmoment µ N·m ✓"
