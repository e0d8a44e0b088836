"""Issue 13: an upload is bounded by its decoded size, and /signals of a dataset by points per response.

A compressed Parquet or MDF4 file of a few kB can decode into tens of millions of samples; the
reader counts rows x columns from the file's own metadata (Parquet footer, MDF4 channel groups,
CSV line count) and refuses with a 413 naming ``dataset_max_samples`` and the decoded size, before
decoding, and stores nothing.
"""

from __future__ import annotations

import io
import json
import tracemalloc
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from fastapi.testclient import TestClient

from engine_core import DatasetTooLarge, read_table, write_mf4
from server.app import create_app
from server.settings import Settings

MAX_SAMPLES = 1_000_000


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[TestClient, Settings]]:
    settings = Settings(
        data_dir=tmp_path_factory.mktemp("bounds"),
        max_workers=1,
        warm_up=False,
        dataset_max_samples=MAX_SAMPLES,
        signals_max_points=500,
    )
    with TestClient(create_app(settings)) as c:
        yield c, settings


def _upload(c: TestClient, name: str, body: bytes) -> Any:
    return c.post("/api/datasets", files={"file": (name, body, "application/octet-stream")})


def _bomb_parquet(rows: int, cols: int) -> bytes:
    """Constant columns: dictionary + RLE + zstd make ``rows x cols`` float64 samples a few kB on disk."""
    zero = pa.array(np.zeros(rows))
    table = pa.table({"time_s": zero, **{f"c{i}": zero for i in range(cols - 1)}})
    sink = io.BytesIO()
    pq.write_table(table, sink, compression="zstd", row_group_size=1 << 20)
    return sink.getvalue()


def _stored(settings: Settings) -> list[str]:
    return sorted(p.name for p in settings.datasets_dir.iterdir())


def test_parquet_bomb_is_refused_from_its_footer_before_decoding(client: tuple[TestClient, Settings]) -> None:
    c, settings = client
    body = _bomb_parquet(3_000_000, 10)  # 30 M samples (240 MB as float64) in a small file
    assert len(body) < 200_000
    before = _stored(settings)
    r = _upload(c, "bomb.parquet", body)
    assert r.status_code == 413, r.text
    err = r.json()["error"]
    assert err["field"] == "file" and err["code"] == "payload_too_large"
    assert "dataset_max_samples" in err["message"] and str(MAX_SAMPLES) in err["message"]
    assert "30000000 samples" in err["message"] and "3000000 rows x 10 columns" in err["message"]
    assert _stored(settings) == before  # nothing stored, no temporary upload left
    assert c.get("/api/datasets").json()["total"] == 0


def test_the_parquet_refusal_costs_a_footer_read_not_the_data(tmp_path: Path) -> None:
    # oracles: the Python heap's peak (numpy arrays are traced) and what Arrow's pool still holds, both
    # under 5 MB against 240 MB for the decoded table (without the bound the read decodes it all)
    path = tmp_path / "bomb.parquet"
    path.write_bytes(_bomb_parquet(3_000_000, 10))
    pool = pa.default_memory_pool()
    base = pool.bytes_allocated()
    tracemalloc.start()
    with pytest.raises(DatasetTooLarge) as info:
        read_table(path, "bomb.parquet", max_samples=MAX_SAMPLES)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert info.value.decoded_samples == 30_000_000 and info.value.max_samples == MAX_SAMPLES
    assert peak < 5_000_000 and pool.bytes_allocated() - base < 5_000_000


def test_csv_and_mdf4_are_bounded_too_and_a_file_under_the_limit_is_stored(
    client: tuple[TestClient, Settings], tmp_path: Path
) -> None:
    c, settings = client
    # CSV: 200 001 lines x 6 columns = 1 200 000 > 1 000 000 (counted from the lines and header)
    n = 200_001
    csv = "time_s,a,b,c,d,e\n" + "".join(f"{i * 1e-3:.3f},0,0,0,0,0\n" for i in range(n))
    r = _upload(c, "big.csv", csv.encode())
    assert r.status_code == 413, r.text
    assert f"{n * 6} samples ({n} rows x 6 columns)" in r.json()["error"]["message"]
    # the same rows ended by a lone CR (pyarrow splits on it too; an LF count saw one line): refused alike
    r = _upload(c, "big-cr.csv", csv.replace("\n", "\r").encode())
    assert r.status_code == 413, r.text
    assert f"{n * 6} samples ({n} rows x 6 columns)" in r.json()["error"]["message"]
    # MDF4: one group of 200 000 cycles x 6 channels (master included) = 1 200 000
    t = np.arange(200_000) * 1e-3
    path = tmp_path / "big.mf4"
    write_mf4(path, {"time_s": t, **{k: np.zeros_like(t) for k in "abcde"}}, {}, json.dumps({}))
    r = _upload(c, "big.mf4", path.read_bytes())
    assert r.status_code == 413, r.text
    assert "1200000 samples" in r.json()["error"]["message"]
    assert not [p for p in _stored(settings) if p.endswith(".npz")]
    # the same CSV one row short of the limit's row count is stored: 166 666 rows x 6 = 999 996
    ok = "time_s,a,b,c,d,e\n" + "".join(f"{i * 1e-3:.3f},{i % 7},0,0,0,0\n" for i in range(166_666))
    r = _upload(c, "ok.csv", ok.encode())
    assert r.status_code == 201, r.text
    assert r.json()["n_samples"] == 166_666


def test_an_mdf4_array_channel_is_bounded_by_its_record_bytes(client: tuple[TestClient, Settings], tmp_path: Path) -> None:
    """Found by the security review: one array channel of 10 x 1000 x 1000 bytes is 2 channels x 10 cycles
    to the cycle count, yet 10 MB of records (1.25 M samples at 8 bytes) that asammdf decodes whole."""
    from asammdf import MDF, Signal

    c, settings = client
    t = np.arange(10, dtype=np.float64)
    mdf = MDF(version="4.10")
    mdf.append([Signal(np.zeros((10, 1000, 1000), np.uint8), t, name="arr"), Signal(np.zeros(10), t, name="x")])
    path = tmp_path / "array-bomb.mf4"
    mdf.save(path, compression=2)
    mdf.close()
    assert path.stat().st_size < 100_000  # a small file
    r = _upload(c, "array-bomb.mf4", path.read_bytes())
    assert r.status_code == 413, r.text
    assert "bytes of channel records" in r.json()["error"]["message"]
    assert not [p for p in _stored(settings) if p.endswith(".npz") and "array" in p]


def test_mdf4_resampling_grid_is_bounded(tmp_path: Path) -> None:
    # two channel groups, 1000 samples each: one at 1 MHz, one at 1 Hz; the common grid at 1 MHz over the
    # overlap would be ~1e9 samples, though each group is small
    from asammdf import MDF, Signal

    mdf = MDF(version="4.10")
    mdf.append([Signal(np.zeros(1000), np.arange(1000) * 1.0, name="slow")])
    fast_t = np.concatenate([np.arange(999) * 1e-6, [999.0]])
    mdf.append([Signal(np.zeros(1000), fast_t, name="fast")])
    path = tmp_path / "grid.mf4"
    mdf.save(path, overwrite=True)
    mdf.close()
    with pytest.raises(DatasetTooLarge) as info:
        read_table(path, "grid.mf4", max_samples=MAX_SAMPLES)
    assert info.value.decoded_samples > 100 * MAX_SAMPLES


def test_dataset_signals_follow_the_runs_points_cap(client: tuple[TestClient, Settings]) -> None:
    c, _ = client
    n = 20_000
    csv = "time_s,torque_nm [Nm]\n" + "".join(f"{i * 1e-3:.3f},{(i % 1000) - 500}\n" for i in range(n))
    dataset_id = _upload(c, "cap.csv", csv.encode()).json()["id"]
    # a viewer asking for a million points gets at most signals_max_points (500 here), and is told so
    body = c.get(f"/api/datasets/{dataset_id}/signals", params={"max_points": 1_000_000}).json()
    assert body["n_samples"] == n and body["decimated"] is True and body["max_points"] == 500
    assert len(body["t"]) <= 500 and len(body["channels"]["torque_nm"]) == len(body["t"])
    # min/max decimation keeps the peaks: the sawtooth's extremes survive exactly
    assert max(body["channels"]["torque_nm"]) == 499.0 and min(body["channels"]["torque_nm"]) == -500.0
    # no max_points: signals_default_max_points (2000) capped at 500 as well
    default = c.get(f"/api/datasets/{dataset_id}/signals").json()
    assert default["max_points"] == 500 and len(default["t"]) <= 500
    # beyond the route's own bound it is a 422 naming the field and the range
    r = c.get(f"/api/datasets/{dataset_id}/signals", params={"max_points": 10_000_000})
    assert r.status_code == 422 and r.json()["error"]["field"] == "max_points"
    assert "1000000" in r.json()["error"]["message"]


def test_dataset_views_decode_at_most_two_at_once_and_are_kept(client: tuple[TestClient, Settings]) -> None:
    """Found by the security review: eight parallel views of a 22 M-sample dataset each decoded the whole
    table (3.3 GB together). Now at most DECODE_SLOTS decode at once, and a view once made is served again."""
    import threading
    import time as _time

    from server.datasets import DECODE_SLOTS

    c, _ = client
    service = c.app.state.service.datasets  # type: ignore[attr-defined]
    csv = "time_s,y\n" + "".join(f"{i * 1e-3:.3f},{i % 13}\n" for i in range(5000))
    ids = [_upload(c, f"view{k}.csv", csv.encode()).json()["id"] for k in range(6)]
    inside, peak, loads = 0, 0, 0
    lock = threading.Lock()
    real_load = service.load

    def slow_load(dataset_id: str) -> Any:
        nonlocal inside, peak, loads
        with lock:
            inside += 1
            loads += 1
            peak = max(peak, inside)
        _time.sleep(0.2)
        try:
            return real_load(dataset_id)
        finally:
            with lock:
                inside -= 1

    service.load = slow_load
    try:
        threads = [threading.Thread(target=service.signals, args=(d,), kwargs={"max_points": 400}) for d in ids]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        assert peak == DECODE_SLOTS == 2 and loads == 6
        again = service.signals(ids[0], max_points=400)  # kept: no decode
        assert loads == 6 and len(again.t) <= 400
    finally:
        service.load = real_load
