"""Sweep throughput: a Monte Carlo robustness sweep of the gain-scheduled + DOB cruise, local pool vs Dask.

Members: the paper's 10 -> 70 Nm ramp, 30 s of bench time each, controller designed once on the
nominal plant (the shared preparation) and run against a plant with shaft inertia, friction,
induction delay and encoder noise drawn per member.  The same members run on

* the local process pool (2 processes, the embedded default: :class:`server.executors.LocalPoolExecutor`),
* a local Dask cluster of real processes on 127.0.0.1 (``dask scheduler`` and ``dask worker
  --nworkers N --nthreads 1``) with 1 and with 2 workers (:class:`server.executors.DaskExecutor`),

side by side in one run; members/s excludes the shared design, which is timed on its own.  The
per-member overhead Dask adds is measured on tiny members (a 10 ms bench run each) where the
work itself is negligible: (Dask wall - local wall) / members, same batching.  With fewer than
1000 members the time of the full 1000 is extrapolated from the measured rate (and said so).

    python bench/bench_sweep.py                  # the full 1000 members (about 10 min per executor on 2 cores)
    python bench/bench_sweep.py --members 100    # fewer, extrapolated to 1000
"""

from __future__ import annotations

import argparse
import contextlib
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from engine_core.config import SweepConfig, parse_run_config
from engine_core.plant import params as P
from engine_core.sweep import SweepMemberResult, expand_sweep, sweep_batch_size, sweep_batches
from server.executors import DaskExecutor, LocalPoolExecutor, MemberExecutor
from server.testing import free_port
from server.worker import warm_up

FULL_MEMBERS = 1000

CRUISE = {"kind": "cruise", "duration_s": 30.0, "controllers": ["gain_scheduled_dob"], "noise": {"speed_noise_rpm": 0.5}}


def _spread(value: float, fraction: float = 0.2) -> dict[str, Any]:
    return {"type": "uniform", "low": value * (1 - fraction), "high": value * (1 + fraction)}


#: +-20 % around the nominal plant (engine_core.plant.params), encoder noise 0-1 rpm.
DISTRIBUTIONS = {
    "plant.shaft.inertia_kgm2": _spread(P.ShaftParams.inertia_kgm2),
    "plant.shaft.friction_nms_per_rad": _spread(P.ShaftParams.friction_nms_per_rad),
    "plant.engine.induction_to_power_deg": _spread(P.EngineParams.induction_to_power_deg),
    "noise.speed_noise_rpm": {"type": "uniform", "low": 0.0, "high": 1.0},
}


def _sweep(base: dict[str, Any], n: int, distributions: dict[str, Any]) -> SweepConfig:
    cfg = parse_run_config(
        {"kind": "sweep", "base": base, "seed": 2026, "monte_carlo": {"samples": n, "distributions": distributions}},
        max_duration_s=3600,
    )
    assert isinstance(cfg, SweepConfig)
    return cfg


def _timed(executor: MemberExecutor, cfg: SweepConfig) -> tuple[float, float, list[SweepMemberResult]]:
    """(wall to the first member result ~ the shared preparation, wall of everything, results)."""
    members = expand_sweep(cfg, max_duration_s=3600)
    results: list[SweepMemberResult] = []
    first: list[float] = []
    t0 = time.perf_counter()

    def on_results(batch: list[SweepMemberResult]) -> None:
        if not first:
            first.append(time.perf_counter() - t0 - sum(r.wall_s for r in batch))
        results.extend(batch)

    size = sweep_batch_size(len(members), executor.n_workers())
    executor.run(dict(cfg.base), sweep_batches(members, size), False, on_results=on_results, should_cancel=lambda: False)
    return first[0], time.perf_counter() - t0, results


def _dask(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    with log.open("ab") as fh:
        return subprocess.Popen([sys.executable, "-m", *args], stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)


def _end(proc: subprocess.Popen[bytes]) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=5)


@contextlib.contextmanager
def dask_cluster(n_workers: int) -> Iterator[str]:
    """``dask scheduler`` and ``dask worker --nworkers n_workers`` as separate processes; yields the address."""
    from distributed import Client

    with tempfile.TemporaryDirectory() as tmp:
        logs = Path(tmp)
        address = f"tcp://127.0.0.1:{free_port()}"
        port = address.rsplit(":", 1)[1]
        scheduler = _dask(
            ["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", port, "--no-dashboard"], logs / "scheduler.log"
        )
        worker_args = ["--nworkers", str(n_workers), "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1"]
        workers = _dask(["distributed.cli.dask_worker", address, *worker_args, "--local-directory", tmp], logs / "workers.log")
        try:
            with Client(address, timeout=60, set_as_default=False) as c:
                c.wait_for_workers(n_workers, timeout=120)
            yield address
        finally:
            _end(workers)
            _end(scheduler)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--members", type=int, default=FULL_MEMBERS, help=f"{FULL_MEMBERS} (the default) is the full sweep")
    ap.add_argument("--tiny-members", type=int, default=2000)
    args = ap.parse_args()
    os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(os.path.dirname(__file__), "..", ".numba-cache"))
    names = list(DISTRIBUTIONS)
    cruise = _sweep(CRUISE, args.members, DISTRIBUTIONS)
    tiny = _sweep(
        {"kind": "bench", "duration_s": 0.01, "throttle": {"type": "constant", "value_deg": 5.0}},
        args.tiny_members,
        {"throttle.value_deg": {"type": "uniform", "low": 3, "high": 8}},
    )
    print(f"Monte Carlo over {', '.join(names)}; {args.members} GS+DOB cruise members of 30 s; {os.cpu_count()} cores")
    print("load average at start (1/5/15 min, others' work included): " + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    rows = []
    with ProcessPoolExecutor(2, mp_context=mp.get_context("spawn"), initializer=warm_up) as pool:
        local = LocalPoolExecutor(lambda: pool, 2)
        rows.append(("local pool, 2 processes", *_timed(local, cruise)))
        tiny_local = _timed(local, tiny)[1]
    tiny_dask = {}
    for n_workers in (1, 2):
        with dask_cluster(n_workers) as address:
            dask = DaskExecutor(address)
            try:
                rows.append((f"Dask, {n_workers} worker{'s' if n_workers > 1 else ''}", *_timed(dask, cruise)))
                if n_workers == 2:
                    tiny_dask[n_workers] = _timed(dask, tiny)[1]
            finally:
                dask.close()
    full = f"{FULL_MEMBERS} s" + ("" if args.members == FULL_MEMBERS else " (extrap.)")
    print(f"{'executor':<26}{'design s':>9}{'members s':>11}{'members/s':>11}{'ok':>6}{full:>17}")
    rate = {}
    for name, prep_s, wall_s, results in rows:
        work_s = wall_s - prep_s
        rate[name] = len(results) / work_s
        ok = sum(r.status == "succeeded" for r in results)
        print(f"{name:<26}{prep_s:>9.1f}{work_s:>11.1f}{rate[name]:>11.3f}{ok:>6}{prep_s + FULL_MEMBERS / rate[name]:>17.0f}")
    print("load average at end: " + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    print(
        f"Dask 1 -> 2 workers: x{rate['Dask, 2 workers'] / rate['Dask, 1 worker']:.2f}; "
        f"Dask 2 workers / local pool: x{rate['Dask, 2 workers'] / rate['local pool, 2 processes']:.2f}"
    )
    print(
        f"{args.tiny_members} tiny members (10 ms bench runs): local pool {tiny_local:.2f} s, Dask 2 workers {tiny_dask[2]:.2f} s; "
        f"Dask overhead {(tiny_dask[2] - tiny_local) / args.tiny_members * 1e3:+.3f} ms per member"
    )


if __name__ == "__main__":
    main()
