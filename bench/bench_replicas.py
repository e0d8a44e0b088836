"""Two replicas under 100 clients: list and detail p50/p99, and stream watchers on both.

Two ``uvicorn`` replicas on one (throwaway) PostgreSQL database and one data dir, with a seeded
history; 100 concurrent clients (half on each replica, as a round-robin proxy spreads them) read
the list and single runs; then paced runs posted to one replica are watched by WebSocket clients
on both, and the frames each watcher got per second are compared (relayed vs local).  Peer in the
same run: one replica alone under the same 100 clients.

    python bench/bench_replicas.py --clients 100 --requests 20 --watchers 10
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import ssl
import statistics
import tempfile
import time
from pathlib import Path

import httpx
import websockets
from bench_history import seed  # type: ignore[import-not-found]
from sqlalchemy import create_engine, text

from server.testing import postgres_database, start_server, stop_server


async def _clients(bases: list[str], ids: list[str], n_clients: int, n_requests: int) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {"list": [], "detail": []}

    async def one(k: int, c: httpx.AsyncClient) -> None:
        for j in range(n_requests):
            kind = "list" if j % 2 == 0 else "detail"
            path = (
                f"/api/runs?limit=50&offset={(k * 7 + j) % 20 * 50}"
                if kind == "list"
                else f"/api/runs/{ids[(k * 31 + j) % len(ids)]}"
            )
            t = time.perf_counter()
            (await c.get(path)).raise_for_status()
            out[kind].append((time.perf_counter() - t) * 1e3)

    # Every client is built before any request is timed, on one SSL context: an AsyncClient loads the CA
    # bundle when it is built (7 ms, 280 ms at a load of 27), synchronously on this one event loop, so 100
    # clients built inside the timed coroutines added their 28 s to the first requests in flight (each
    # client's first request was a list: the list's "multi-second p99" was this, not the servers).
    ssl_context = ssl.create_default_context()
    async with contextlib.AsyncExitStack() as stack:
        clients = [
            await stack.enter_async_context(httpx.AsyncClient(base_url=bases[k % len(bases)], timeout=60, verify=ssl_context))
            for k in range(n_clients)
        ]
        await asyncio.gather(*(one(k, c) for k, c in enumerate(clients)))
    return out


async def _watch(base: str, run_id: str) -> tuple[int, float]:
    url = base.replace("http://", "ws://") + f"/api/runs/{run_id}/stream?channels=speed_rpm"
    frames, t0 = 0, time.perf_counter()
    async with websockets.connect(url, open_timeout=20) as ws:
        async for raw in ws:
            msg = json.loads(raw)
            if msg["type"] == "frame":
                frames += 1
            elif msg["type"] == "end":
                break
    return frames, time.perf_counter() - t0


def _pct(v: list[float], q: int) -> float:
    return statistics.quantiles(v, n=100, method="inclusive")[q - 1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=100)
    ap.add_argument("--requests", type=int, default=20, help="per client")
    ap.add_argument("--watchers", type=int, default=10, help="per replica")
    ap.add_argument("--runs", type=int, default=10_000, help="seeded history")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp, postgres_database("ebbench") as url:
        ids = seed(url, args.runs)
        env = {
            "ENGINEBENCH_DATABASE_URL": url,
            "ENGINEBENCH_MAX_WORKERS": "1",
            "ENGINEBENCH_WARM_UP": "true",
            "ENGINEBENCH_JOB_MAX_REALTIME_FACTOR": "5",
        }
        procs = [start_server(Path(tmp) / "data", env=env) for _ in range(2)]
        try:
            bases = [b for _, b in procs]
            print(f"{args.runs} runs in PostgreSQL; {args.clients} clients x {args.requests} requests")
            print(f"{'setup':<22}{'list p50/p99 ms':>22}{'detail p50/p99 ms':>22}{'req/s':>9}")
            for name, targets in (("one replica", bases[:1]), ("two replicas", bases)):
                t0 = time.perf_counter()
                r = asyncio.run(_clients(targets, ids, args.clients, args.requests))
                rate = (len(r["list"]) + len(r["detail"])) / (time.perf_counter() - t0)
                print(
                    f"{name:<22}{statistics.median(r['list']):>10.1f} / {_pct(r['list'], 99):>8.1f}"
                    f"{statistics.median(r['detail']):>10.1f} / {_pct(r['detail'], 99):>8.1f}{rate:>9.0f}"
                )
            rid = httpx.post(f"{bases[0]}/api/runs", json={"kind": "bench", "duration_s": 20.0}, timeout=10).json()["id"]

            async def watch_all() -> list[tuple[int, float]]:
                return await asyncio.gather(*(_watch(bases[k % 2], rid) for k in range(2 * args.watchers)))

            res = asyncio.run(watch_all())
            engine = create_engine(url)
            with engine.connect() as conn:
                pid = conn.execute(
                    text("SELECT r.pid FROM runs JOIN replicas r ON r.id = runs.replica_id WHERE runs.id = :i"), {"i": rid}
                ).scalar()
            engine.dispose()
            for k in (0, 1):
                mine = [f / s for j, (f, s) in enumerate(res) if j % 2 == k]
                how = "runs it (local hub)" if procs[k][0].pid == pid else "relayed over NOTIFY"
                print(
                    f"watchers on replica {k + 1}: {len(mine)}, frames/s median {statistics.median(mine):.1f} "
                    f"(min {min(mine):.1f}); {how}"
                )
        finally:
            for p, _ in procs:
                stop_server(p)


if __name__ == "__main__":
    main()
