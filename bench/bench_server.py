"""Server benchmark on 127.0.0.1: request latency under load and stream frame rate / latency.

Prints p50/p99 latency of ``GET /api/runs``, ``GET /api/runs/{id}`` and ``POST /api/runs`` with
50 concurrent clients while two paced jobs simulate and, at the same time, frame rate, gaps and
latency for one live session watched by 10 WebSocket clients.  Floors: p99 < 200 ms for list/get,
no stalled frames (no gap > 0.5 s), >= 10 frames/s per watcher.  The whole scenario runs twice:
with authentication off (the loopback default) and on (every request and socket carries an API
token, checked against the database), so the cost of authentication is visible.

The load generator shares the machine's cores with the server, so it is kept cheap and its
cost is reported: the 50 clients run as ``LOAD_PROCS`` OS processes, each an asyncio loop
(uvloop when installed) of keep-alive HTTP/1.1 connections on raw streams with prebuilt
requests.  Beside the figures the benchmark prints the CPU time of the load generator, the
server process, its simulation workers and everything else on the machine over the load
window (from ``/proc``), so contention from unrelated processes is visible.

Run: ``python bench/bench_server.py`` (about 30 s).
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
import multiprocessing as mp
import os
import resource
import statistics
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import httpx
import websockets

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from server.testing import start_server, stop_server

N_CLIENTS = 50
LOAD_PROCS = 2
LOAD_S = 8.0
N_WATCHERS = 10
WATCH_S = 6.0
NAMES = ("GET /api/runs", "GET /api/runs/{id}", "POST /api/runs")


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))] if s else float("nan")


def _cpu_self_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


# --- the load generator (runs in LOAD_PROCS child processes) ------------------------------
def _requests(host: str, port: int, run_id: str, k: int, auth: str) -> dict[str, bytes]:
    h = f"Host: {host}:{port}\r\n" + (f"Authorization: Bearer {auth}\r\n" if auth else "")
    body = json.dumps({"kind": "bench", "duration_s": 0.2, "label": f"c{k}"}).encode()
    return {
        "GET /api/runs": f"GET /api/runs?limit=50 HTTP/1.1\r\n{h}\r\n".encode(),
        "GET /api/runs/{id}": f"GET /api/runs/{run_id} HTTP/1.1\r\n{h}\r\n".encode(),
        "POST /api/runs": (
            f"POST /api/runs HTTP/1.1\r\n{h}Content-Type: application/json\r\nContent-Length: {len(body)}\r\n\r\n".encode() + body
        ),
    }


async def _exchange(reader: asyncio.StreamReader, writer: asyncio.StreamWriter, raw: bytes) -> int:
    """One request/response on a keep-alive connection; returns the status code."""
    writer.write(raw)
    head = await reader.readuntil(b"\r\n\r\n")
    status = int(head[9:12])
    lower = head.lower()
    i = lower.find(b"\r\ncontent-length:")
    if i < 0:
        raise RuntimeError(f"response without content-length: {head[:200]!r}")
    j = lower.index(b"\r\n", i + 2)
    await reader.readexactly(int(lower[i + 17 : j]))
    return status


async def _load_proc_main(host: str, port: int, run_id: str, ks: list[int], start_at: float, auth: str) -> dict[str, Any]:
    lat: dict[str, list[float]] = {n: [] for n in NAMES}
    errors = 0
    conns = [await asyncio.open_connection(host, port) for _ in ks]
    await asyncio.sleep(max(0.0, start_at - time.time()))
    cpu0 = _cpu_self_s()
    deadline = time.monotonic() + LOAD_S

    async def client(k: int, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        nonlocal errors
        reqs = _requests(host, port, run_id, k, auth)
        i = 0
        while time.monotonic() < deadline:
            i += 1
            name = "POST /api/runs" if i % 10 == 0 else ("GET /api/runs" if i % 2 else "GET /api/runs/{id}")
            t = time.perf_counter()
            status = await _exchange(reader, writer, reqs[name])
            lat[name].append(time.perf_counter() - t)
            if status >= 400:
                errors += 1

    await asyncio.gather(*(client(k, r, w) for k, (r, w) in zip(ks, conns, strict=True)))
    cpu = _cpu_self_s() - cpu0
    for _, w in conns:
        w.close()
    return {"lat": lat, "errors": errors, "cpu_s": cpu}


def _load_proc(host: str, port: int, run_id: str, ks: list[int], start_at: float, auth: str, out: Any) -> None:
    try:
        import uvloop

        run: Any = uvloop.run
    except ImportError:
        run = asyncio.run
    out.put(run(_load_proc_main(host, port, run_id, ks, start_at, auth)))


# --- CPU accounting from /proc ----------------------------------------------------------
_TCK = os.sysconf("SC_CLK_TCK")


def _proc_cpu_s(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / _TCK


def _children(pid: int) -> list[int]:
    out = []
    for p in os.listdir("/proc"):
        if p.isdigit():
            with contextlib.suppress(OSError, IndexError, ValueError):
                if int(Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(p))
    return out


def _machine_busy_s() -> float:
    """CPU time all processes have used so far (user+nice+system+irq+softirq+steal) [s]."""
    f = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return (f[0] + f[1] + f[2] + f[5] + f[6] + f[7]) / _TCK


def load(base: str, run_id: str, server_pid: int, auth: str) -> tuple[dict[str, list[float]], int, dict[str, float]]:
    """Drive the load from LOAD_PROCS processes; returns latencies, error count and CPU accounting."""
    host, port = base.removeprefix("http://").rsplit(":", 1)
    ctx = mp.get_context("spawn")
    out = ctx.Queue()
    start_at = time.time() + 2.0  # the children's start-up (interpreter, imports, connect) is not measured
    procs = [
        ctx.Process(target=_load_proc, args=(host, int(port), run_id, list(range(p, N_CLIENTS, LOAD_PROCS)), start_at, auth, out))
        for p in range(LOAD_PROCS)
    ]
    for p in procs:
        p.start()
    workers = _children(server_pid)
    time.sleep(max(0.0, start_at - time.time()))
    t0, m0 = time.monotonic(), _machine_busy_s()
    s0, w0 = _proc_cpu_s(server_pid), sum(_proc_cpu_s(w) for w in workers)
    results = [out.get(timeout=LOAD_S + 60) for _ in procs]
    wall, m1 = time.monotonic() - t0, _machine_busy_s()
    s1, w1 = _proc_cpu_s(server_pid), sum(_proc_cpu_s(w) for w in workers)
    for p in procs:
        p.join(timeout=10)
    lat = {n: [v for r in results for v in r["lat"][n]] for n in NAMES}
    cpu = {
        "wall_s": wall,
        "loadgen_s": sum(r["cpu_s"] for r in results),
        "server_s": s1 - s0,
        "workers_s": w1 - w0,
        "machine_s": m1 - m0,
    }
    cpu["other_s"] = max(0.0, cpu["machine_s"] - cpu["loadgen_s"] - cpu["server_s"] - cpu["workers_s"])
    return lat, sum(r["errors"] for r in results), cpu


# --- the stream watchers (in this process) ---------------------------------------------
async def watch(base: str, run_id: str, t0_wall: float, factor: float, auth: str) -> dict[str, float]:
    url = base.replace("http://", "ws://") + f"/api/runs/{run_id}/stream?channels=speed_rpm,engine_torque_nm,throttle_deg"
    arrivals: list[float] = []
    latencies: list[float] = []
    dropped = 0
    headers = {"Authorization": f"Bearer {auth}"} if auth else {}
    async with websockets.connect(url, additional_headers=headers) as ws:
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


def _token_for_bench(data: str) -> str:
    """An admin account and API token on a fresh data directory (authentication on)."""
    from server.db import Database
    from server.principal import Principal
    from server.settings import Settings
    from server.users import Identity

    identity = Identity(Database(Settings(data_dir=Path(data)).resolved_database_url))
    identity.add_user("bench", "bench-password-1", "admin")
    _, token = identity.create_token(Principal("bench", "admin", "session"), "bench", "admin")
    identity.db.dispose()
    return token


async def scenario(auth_on: bool) -> bool:
    data = tempfile.mkdtemp(prefix="enginebench-bench-")
    env = {
        "ENGINEBENCH_JOB_MAX_REALTIME_FACTOR": "20",
        "ENGINEBENCH_MAX_QUEUED_JOBS": "5000",
        "ENGINEBENCH_MAX_WORKERS": "2",
        "ENGINEBENCH_QUOTA_ACTIVE_RUNS": "10000",
    }
    token = ""
    if auth_on:
        token = _token_for_bench(data)
        env["ENGINEBENCH_AUTH"] = "on"
    print(f"=== authentication {'ON (API token on every request and socket)' if auth_on else 'off (loopback default)'} ===")
    proc, base = start_server(data, env=env)
    ok = True
    ncpu = os.cpu_count() or 1
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    try:
        async with httpx.AsyncClient(base_url=base, timeout=30, headers=headers) as http:
            jobs = [(await http.post("/api/runs", json={"kind": "bench", "duration_s": 400.0})).json()["id"] for _ in range(2)]
            factor = 1.0
            t_post = time.time()
            live = (await http.post("/api/runs", json={"kind": "live", "realtime_factor": factor, "max_duration_s": 60})).json()
            # the session's simulated t=0 is (within a thread start) its started_at, which is set after the
            # simulator is set up; the POST's midpoint would count that set-up as stream latency
            started = (await http.get(f"/api/runs/{live['id']}")).json()["started_at"]
            t0_wall = datetime.fromisoformat(started).replace(tzinfo=UTC).timestamp() if started else (t_post + time.time()) / 2
        await asyncio.sleep(0.5)
        cpu0 = time.process_time()
        # the load and the watchers at the same time (the watchers start when the load window opens)
        load_task = asyncio.create_task(asyncio.to_thread(load, base, jobs[0], proc.pid, token))
        await asyncio.sleep(2.5)
        results = await asyncio.gather(*(watch(base, live["id"], t0_wall, factor, token) for _ in range(N_WATCHERS)))
        watch_cpu = time.process_time() - cpu0
        lat, errors, cpu = await load_task
        print(
            f"load: {N_CLIENTS} concurrent clients ({LOAD_PROCS} processes) for {LOAD_S:g} s while 2 jobs simulate (paced 20x)"
            f" and {N_WATCHERS} watchers follow a live session"
        )
        for name in NAMES:
            v = lat[name]
            p50, p99 = pct(v, 0.5) * 1e3, pct(v, 0.99) * 1e3
            print(f"  {name:22s} n={len(v):5d}  p50={p50:7.1f} ms  p99={p99:7.1f} ms")
            if name.startswith("GET") and p99 >= 200:
                ok = False
        n_req = sum(len(v) for v in lat.values())
        print(f"  throughput: {n_req / cpu['wall_s']:.0f} requests/s; 4xx/5xx responses: {errors}")
        w, c = cpu["wall_s"], ncpu * cpu["wall_s"]
        print(f"  CPU over the {w:.1f} s window ({ncpu} cores = {c:.1f} CPU-s available):")
        for label, key in (
            ("load generator", "loadgen_s"),
            ("server process", "server_s"),
            ("2 sim workers", "workers_s"),
            ("other processes", "other_s"),
        ):
            print(f"    {label:16s} {cpu[key]:5.2f} CPU-s  ({100 * cpu[key] / c:4.1f}% of the machine)")
        print(
            f"  load generator CPU per request: {1e6 * cpu['loadgen_s'] / max(1, n_req):.0f} us; "
            f"server CPU per request: {1e6 * cpu['server_s'] / max(1, n_req):.0f} us"
        )
        async with httpx.AsyncClient(base_url=base, timeout=30, headers=headers) as http:
            await http.post(f"/api/runs/{live['id']}/estop")
            for rid in jobs:
                await http.post(f"/api/runs/{rid}/cancel")
        print(f"stream: 1 live session (realtime x{factor:g}), {N_WATCHERS} watchers for {WATCH_S:g} s during the load")
        fps = [r["fps"] for r in results]
        gaps = [r["max_gap_s"] for r in results]
        print(f"  frames/s per watcher: min={min(fps):.1f} mean={statistics.mean(fps):.1f} max={max(fps):.1f}")
        print(
            f"  largest gap between frames: {max(gaps) * 1e3:.0f} ms; dropped frames total: {sum(r['dropped'] for r in results):.0f}"
        )
        print(
            f"  sample-to-client latency: p50={statistics.mean(r['lat_p50_s'] for r in results) * 1e3:.0f} ms "
            f"p99(max over watchers)={max(r['lat_p99_s'] for r in results) * 1e3:.0f} ms"
        )
        print(f"  watcher (client) CPU: {watch_cpu:.2f} s")
        if min(fps) < 10 or max(gaps) > 0.5:
            ok = False
        print("floors:", "met" if ok else "NOT met")
    finally:
        stop_server(proc)
    return ok


async def main() -> int:
    results = [await scenario(auth_on) for auth_on in (False, True)]
    return 0 if all(results) else 1


if __name__ == "__main__":
    sys.exit(asyncio.run(main()))
