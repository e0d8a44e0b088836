"""Server benchmark on 127.0.0.1: request latency under load and stream frame rate / latency.

Prints p50/p99 latency of ``GET /api/runs``, ``GET /api/runs/{id}`` and ``POST /api/runs`` with
50 concurrent clients while two paced jobs simulate, then frame rate, gaps and latency for
one live session watched by 10 WebSocket clients.  Floors: p99 < 200 ms for list/get, no
stalled frames (no gap > 0.5 s), >= 10 frames/s per watcher.

Run: ``python bench/bench_server.py`` (about 30 s).
"""

from __future__ import annotations

import asyncio
import itertools
import json
import statistics
import sys
import tempfile
import time

import httpx
import websockets

from server.testing import start_server, stop_server

N_CLIENTS = 50
LOAD_S = 8.0
N_WATCHERS = 10
WATCH_S = 6.0


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))] if s else float("nan")


async def load(base: str, run_id: str) -> dict[str, list[float]]:
    lat: dict[str, list[float]] = {"GET /api/runs": [], "GET /api/runs/{id}": [], "POST /api/runs": []}
    errors = 0
    deadline = time.monotonic() + LOAD_S
    limits = httpx.Limits(max_connections=N_CLIENTS, max_keepalive_connections=N_CLIENTS)
    async with httpx.AsyncClient(base_url=base, timeout=30, limits=limits) as http:

        async def client(k: int) -> None:
            nonlocal errors
            i = 0
            while time.monotonic() < deadline:
                i += 1
                if i % 10 == 0:
                    name, coro = "POST /api/runs", http.post("/api/runs", json={"kind": "bench", "duration_s": 0.2, "label": f"c{k}"})
                elif i % 2:
                    name, coro = "GET /api/runs", http.get("/api/runs", params={"limit": 50})
                else:
                    name, coro = "GET /api/runs/{id}", http.get(f"/api/runs/{run_id}")
                t = time.perf_counter()
                r = await coro
                lat[name].append(time.perf_counter() - t)
                if r.status_code >= 400:
                    errors += 1

        await asyncio.gather(*(client(k) for k in range(N_CLIENTS)))
    lat["errors"] = [float(errors)]
    return lat


async def watch(base: str, run_id: str, t0_wall: float, factor: float) -> dict[str, float]:
    url = base.replace("http://", "ws://") + f"/api/runs/{run_id}/stream?channels=speed_rpm,engine_torque_nm,throttle_deg"
    arrivals: list[float] = []
    latencies: list[float] = []
    dropped = 0
    async with websockets.connect(url) as ws:
        end = time.monotonic() + WATCH_S
        while time.monotonic() < end:
            msg = json.loads(await asyncio.wait_for(ws.recv(), timeout=5))
            if msg["type"] != "frame":
                continue
            now = time.time()
            arrivals.append(time.monotonic())
            latencies.append(now - (t0_wall + msg["t"][-1] / factor))
            dropped = msg["dropped"]
    gaps = [b - a for a, b in itertools.pairwise(arrivals)]
    return {
        "fps": (len(arrivals) - 1) / (arrivals[-1] - arrivals[0]) if len(arrivals) > 1 else 0.0,
        "max_gap_s": max(gaps) if gaps else float("inf"),
        "lat_p50_s": pct(latencies, 0.5),
        "lat_p99_s": pct(latencies, 0.99),
        "dropped": float(dropped),
    }


async def main() -> int:
    data = tempfile.mkdtemp(prefix="enginebench-bench-")
    env = {"ENGINEBENCH_JOB_MAX_REALTIME_FACTOR": "20", "ENGINEBENCH_MAX_QUEUED_JOBS": "5000", "ENGINEBENCH_MAX_WORKERS": "2"}
    proc, base = start_server(data, env=env)
    ok = True
    try:
        async with httpx.AsyncClient(base_url=base, timeout=30) as http:
            jobs = [(await http.post("/api/runs", json={"kind": "bench", "duration_s": 400.0})).json()["id"] for _ in range(2)]
            await asyncio.sleep(0.5)
            lat = await load(base, jobs[0])
            print(f"load: {N_CLIENTS} concurrent clients for {LOAD_S:g} s while 2 jobs simulate (paced 20x)")
            for name in ("GET /api/runs", "GET /api/runs/{id}", "POST /api/runs"):
                v = lat[name]
                p50, p99 = pct(v, 0.5) * 1e3, pct(v, 0.99) * 1e3
                print(f"  {name:22s} n={len(v):5d}  p50={p50:7.1f} ms  p99={p99:7.1f} ms")
                if name.startswith("GET") and p99 >= 200:
                    ok = False
            print(f"  4xx/5xx responses: {int(lat['errors'][0])}")
            for rid in jobs:
                await http.post(f"/api/runs/{rid}/cancel")

            factor = 1.0
            t_post = time.time()
            live = (await http.post("/api/runs", json={"kind": "live", "realtime_factor": factor, "max_duration_s": 60})).json()
            t0_wall = (t_post + time.time()) / 2
            results = await asyncio.gather(*(watch(base, live["id"], t0_wall, factor) for _ in range(N_WATCHERS)))
            await http.post(f"/api/runs/{live['id']}/estop")
        print(f"stream: 1 live session (realtime x{factor:g}), {N_WATCHERS} watchers for {WATCH_S:g} s")
        fps = [r["fps"] for r in results]
        gaps = [r["max_gap_s"] for r in results]
        print(f"  frames/s per watcher: min={min(fps):.1f} mean={statistics.mean(fps):.1f} max={max(fps):.1f}")
        print(f"  largest gap between frames: {max(gaps) * 1e3:.0f} ms; dropped frames total: {sum(r['dropped'] for r in results):.0f}")
        print(f"  sample-to-client latency: p50={statistics.mean(r['lat_p50_s'] for r in results) * 1e3:.0f} ms "
              f"p99(max over watchers)={max(r['lat_p99_s'] for r in results) * 1e3:.0f} ms")
        if min(fps) < 10 or max(gaps) > 0.5:
            ok = False
        print("floors:", "met" if ok else "NOT met")
    finally:
        stop_server(proc)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(asyncio.run(main()))
