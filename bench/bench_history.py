"""History at scale: run list and run detail latency with 1 k / 10 k / 100 k stored runs, SQLite vs PostgreSQL.

A real server (uvicorn subprocess) per back end and scale, on a history seeded straight into the
database (Core bulk inserts of realistic rows: a bench config, a summary, a few events).  Requests
vary the page (offset) and the run, so the server's read cache does not answer them all; "deep" is
a keyset page (``cursor``) at a random place in the whole history.  PostgreSQL is vacuumed and
analysed after seeding, as autovacuum would do within a minute of a bulk load.

    python bench/bench_history.py                   # 1k, 10k, 100k on both back ends
    python bench/bench_history.py --scales 1000 10000 --requests 300

PostgreSQL: a throwaway database on ENGINEBENCH_TEST_POSTGRES_URL's server (default 127.0.0.1:5432).
"""

from __future__ import annotations

import argparse
import os
import random
import statistics
import tempfile
import time
import uuid
from datetime import UTC, datetime, timedelta
from pathlib import Path

import httpx
from sqlalchemy import create_engine, insert, text

from server.cursor import encode_cursor
from server.db import Database, RunRow
from server.history import ListQuery
from server.testing import postgres_database, start_server, stop_server

CONFIG = {"kind": "bench", "duration_s": 10.0, "label": "", "seed": 0, "throttle": {"type": "constant", "value_deg": 5.0}}
SUMMARY = {"n_samples": 10000, "duration_s": 10.0, "final_speed_rpm": 2000.0, "max_abs_speed_error_rpm": 0.4}


T0 = datetime(2026, 1, 1, tzinfo=UTC)


def seed(url: str, n: int) -> list[str]:
    """Insert ``n`` finished runs in batches of 5000 (run ``k`` created at T0 + 30 k s); returns their ids."""
    db = Database(url)  # migrates an empty database
    ids = []
    for lo in range(0, n, 5000):
        rows = []
        for k in range(lo, min(n, lo + 5000)):
            rid = uuid.uuid4().hex
            ids.append(rid)
            created = T0 + timedelta(seconds=30 * k)
            rows.append(
                {
                    "id": rid,
                    "kind": "bench" if k % 5 else "cruise",
                    "status": "succeeded" if k % 11 else "tripped",
                    "label": f"run {k} 5deg",
                    "notes": "",
                    "config": CONFIG,
                    "seed": k,
                    "code_version": "0.1.0",
                    "rerun_of": None,
                    "created_at": created,
                    "started_at": created,
                    "finished_at": created + timedelta(seconds=1),
                    "wall_duration_s": 0.8 + (k % 7) * 0.01,
                    "progress": 1.0,
                    "progress_message": "",
                    "reason": "",
                    "summary": SUMMARY,
                    "events": [{"time_s": 1.0, "kind": "command", "message": "throttle 5 deg"}],
                    "signals_file": None,
                    "n_samples": 10000,
                    "sim_duration_s": 10.0,
                }
            )
        db.write(lambda s, rows=rows: s.execute(insert(RunRow), rows))
    db.dispose()
    if url.startswith("postgresql"):
        engine = create_engine(url, isolation_level="AUTOCOMMIT")
        with engine.connect() as conn:
            conn.execute(text("VACUUM ANALYZE runs"))
        engine.dispose()
    return ids


def p(values: list[float], q: float) -> float:
    return statistics.quantiles(values, n=100, method="inclusive")[int(q) - 1] if len(values) > 1 else values[0]


def measure(base_url: str, ids: list[str], n_requests: int) -> dict[str, tuple[float, float]]:
    rng = random.Random(0)
    out = {}
    with httpx.Client(base_url=base_url, timeout=30) as c:
        for name, make in (
            ("list", lambda: f"/api/runs?limit=50&offset={rng.randrange(0, 20) * 50}"),
            ("list+filter", lambda: f"/api/runs?limit=50&kind=cruise&q=run%20{rng.randrange(1, 9)}"),
            ("deep", lambda: f"/api/runs?limit=50&cursor={_deep_cursor(ids, rng.randrange(len(ids)))}"),
            ("detail", lambda: f"/api/runs/{rng.choice(ids)}"),
        ):
            for _ in range(10):  # warm
                c.get(make()).raise_for_status()
            times = []
            for _ in range(n_requests):
                path = make()
                t = time.perf_counter()
                c.get(path).raise_for_status()
                times.append((time.perf_counter() - t) * 1e3)
            out[name] = (statistics.median(times), p(times, 99))
    return out


def _deep_cursor(ids: list[str], k: int) -> str:
    """The newest-first cursor just after run ``k`` of :func:`seed`, in the unfiltered list (its scope)."""
    return encode_cursor("-created_at", T0 + timedelta(seconds=30 * k), ids[k], ListQuery().scope)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scales", type=int, nargs="+", default=[1000, 10_000, 100_000])
    ap.add_argument("--requests", type=int, default=200)
    ap.add_argument("--backends", nargs="+", default=["sqlite", "postgresql"])
    args = ap.parse_args()
    print(
        f"{'back end':<11}{'runs':>8}  {'seed s':>7}  "
        + "  ".join(f"{n + ' p50/p99 ms':>24}" for n in ("list", "list+filter", "deep", "detail"))
    )
    print("load average at start (1/5/15 min, others' work included): " + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    for backend in args.backends:
        for n in args.scales:
            with (
                tempfile.TemporaryDirectory() as tmp,
                postgres_database("ebbench") if backend == "postgresql" else _sqlite(Path(tmp)) as url,
            ):
                t0 = time.perf_counter()
                ids = seed(url, n)
                seeded_s = time.perf_counter() - t0
                proc, base = start_server(
                    Path(tmp) / "data",
                    env={"ENGINEBENCH_DATABASE_URL": url, "ENGINEBENCH_WARM_UP": "false", "ENGINEBENCH_MAX_WORKERS": "1"},
                )
                try:
                    r = measure(base, ids, args.requests)
                finally:
                    stop_server(proc)
            print(
                f"{backend:<11}{n:>8}  {seeded_s:>7.1f}  " + "  ".join(f"{r[k][0]:>11.2f} / {r[k][1]:>9.2f}" for k in r),
                flush=True,
            )
    print("load average at end: " + " ".join(f"{x:.2f}" for x in os.getloadavg()))


class _sqlite:
    """The SQLite file a server in ``tmp/data`` uses by default, as a context manager like postgres_database."""

    def __init__(self, tmp: Path) -> None:
        (tmp / "data").mkdir(parents=True, exist_ok=True)
        self.url = f"sqlite:///{(tmp / 'data' / 'enginebench.sqlite3').resolve()}"

    def __enter__(self) -> str:
        return self.url

    def __exit__(self, *exc: object) -> None:
        return None


if __name__ == "__main__":
    main()
