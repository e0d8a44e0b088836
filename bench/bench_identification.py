"""Benchmark of identification at a record's native rate: time and peak memory against length.

Record: an engine-like 1 kHz chirp (truth throttle_deg -> torque_nm, gain 13 Nm/deg, poles
tau = 62 ms and 20 ms, 30 ms input delay, a mild cubic softening, chirp 0.1-10 Hz, output
noise 1 % of the output std), 10 k, 100 k and 1 M samples.  Each fit runs in a fresh
process (``multiprocessing`` spawn), so the peak resident memory it reports (``ru_maxrss``)
is that fit's own, imports included (the idle-process baseline is printed once).  No
decimation: the issue's floor is 15 s and 1 GB per method at 1 M samples, the goal 5 s and
500 MB.  Peers, where they run: nfoursid (N4SID) and sysidentpy (polynomial NARX), in their
own venv (the bench extras downgrade numpy): ``python -m venv /tmp/peers &&
/tmp/peers/bin/pip install nfoursid sysidentpy``, then pass ``--peers /tmp/peers/bin/python``.

Also: upload parsing of a ~100 MB CSV and a ~100 MB MDF4 file (:func:`read_table`).

Run: ``python bench/bench_identification.py [--lengths 10000 100000 1000000] [--methods ss tf hw narx]
[--peers PYTHON] [--limit-s 120] [--no-files]``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

DT_S = 1e-3


def engine_like_record(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(throttle_deg, torque_nm) deviations, ``n`` samples at 1 kHz; the chirp spans the record."""
    import scipy.signal

    rng = np.random.default_rng(seed)
    duration = n * DT_S
    t = np.arange(n) * DT_S
    w1, w2 = 2 * np.pi * 0.1, 2 * np.pi * 10.0
    u = np.cos(w1 * t + (w2 - w1) * t**2 / (2 * duration))
    s = u - 0.08 * u**3
    delay = round(0.030 / DT_S)
    s_delayed = np.concatenate([np.full(delay, s[0]), s[:-delay]])
    num, den = scipy.signal.cont2discrete(([13.0], np.polymul([0.062, 1.0], [0.020, 1.0])), DT_S, method="zoh")[:2]
    y = scipy.signal.lfilter(np.ravel(num), den, s_delayed)
    return u, y + 0.01 * np.std(y) * rng.standard_normal(n)


def _fit_in_child(method: str, n: int, queue: Any) -> None:
    from engine_core.identification import identify

    u, y = engine_like_record(n)
    t0 = time.perf_counter()
    c0 = time.process_time()
    try:
        model = identify(method, u=u, y=y, dt_s=DT_S, nk="auto")  # type: ignore[arg-type]
        out: dict[str, Any] = {"fit": model.report.fit_percent, "delay": model.report.input_delay}
    except Exception as exc:  # a failure is a figure too
        out = {"error": f"{type(exc).__name__}: {exc}"}
    out["time_s"] = time.perf_counter() - t0
    out["cpu_s"] = time.process_time() - c0  # on a shared machine wall time is inflated by the load; CPU time is not
    out["peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    queue.put(out)


def _baseline_in_child(queue: Any) -> None:
    import engine_core.identification  # noqa: F401  (the imports every fit pays)

    queue.put({"peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024})


def _run_child(target: Any, args: tuple[Any, ...], limit_s: float) -> dict[str, Any]:
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=target, args=(*args, queue))
    proc.start()
    proc.join(limit_s)
    if proc.is_alive():
        proc.kill()
        proc.join()
        return {"error": f"stopped after {limit_s:g} s"}
    return dict(queue.get()) if not queue.empty() else {"error": f"exit code {proc.exitcode}"}


_PEER_SCRIPT = r"""
import json, resource, sys, time
import numpy as np
data = np.load(sys.argv[1]); u, y = data["u"], data["y"]; which = sys.argv[2]
t0 = time.perf_counter()
def fit(yy, yh):
    return float(100 * (1 - np.linalg.norm(yy - yh) / np.linalg.norm(yy - yy.mean())))
if which == "nfoursid":
    import pandas as pd
    from nfoursid.nfoursid import NFourSID
    model = NFourSID(pd.DataFrame({"u": u, "y": y}), output_columns=["y"], input_columns=["u"], num_block_rows=10)
    model.subspace_identification()
    ss, _ = model.system_identification(rank=2)
    import scipy.signal
    yh = scipy.signal.dlsim((ss.a, ss.b, ss.c, ss.d, 1.0), u)[1][:, 0]
    f = fit(y, yh)
    note = "order 2 and no input delay: nfoursid estimates none, and the record's 30 ms is not modelled"
else:
    from sysidentpy.basis_function import Polynomial
    from sysidentpy.model_structure_selection import FROLS
    model = FROLS(order_selection=False, n_terms=8, ylag=2, xlag=35, basis_function=Polynomial(degree=2))
    model.fit(X=u.reshape(-1, 1), y=y.reshape(-1, 1))
    yh = model.predict(X=u.reshape(-1, 1), y=y[:35].reshape(-1, 1), steps_ahead=None)
    f = fit(y[35:], yh[35:, 0])
    note = "" if np.isfinite(f) else "its free-run simulation diverged (non-finite output), so no fit"
print(json.dumps({"fit": f if np.isfinite(f) else None, "note": note, "time_s": time.perf_counter() - t0,
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def _peer(python: str, which: str, n: int, limit_s: float) -> dict[str, Any]:
    u, y = engine_like_record(n)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "rec.npz"
        np.savez(path, u=u, y=y)
        try:
            out = subprocess.run([python, "-c", _PEER_SCRIPT, str(path), which], capture_output=True, text=True, timeout=limit_s)
        except subprocess.TimeoutExpired:
            return {"error": f"stopped after {limit_s:g} s"}
    if out.returncode != 0:
        return {"error": (out.stderr.strip().splitlines() or ["failed"])[-1][:120]}
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def _row(label: str, n: int, r: dict[str, Any], ref: dict[str, Any] | None = None) -> str:
    if "error" in r:
        return f"{label:22s} {n:>9,d}   {r['error']}"
    ratio = ""
    if ref is not None and "time_s" in ref and "error" not in ref:
        ratio = f"   x{r['time_s'] / ref['time_s']:.2f} time vs engine_core ss"
    extra = f"  delay {r['delay']}" if r.get("delay") is not None else ""
    cpu = f" (cpu {r['cpu_s']:.2f} s)" if "cpu_s" in r else ""
    fit = "   fit     — " if r["fit"] is None else f"   fit {r['fit']:7.2f} %"
    note = f"   ({r['note']})" if r.get("note") else ""
    return f"{label:22s} {n:>9,d} {r['time_s']:9.2f} s{cpu} {r['peak_mb']:9.0f} MB{fit}{extra}{ratio}{note}"


def _parse_in_child(path: str, name: str, queue: Any) -> None:
    from engine_core.datasets.readers import read_table

    t0 = time.perf_counter()
    table = read_table(Path(path), name)
    queue.put(
        {
            "time_s": time.perf_counter() - t0,
            "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "rows": table.n_samples,
            "channels": len(table.channels),
        }
    )


def bench_files(limit_s: float) -> None:
    """Parse a ~100 MB CSV and a ~100 MB MDF4 file (8 float channels + time)."""
    from asammdf import MDF, Signal

    n = 1_150_000
    rng = np.random.default_rng(1)
    cols = {"time_s": np.arange(n) * DT_S, **{f"ch{k}_nm": rng.standard_normal(n) for k in range(8)}}
    with tempfile.TemporaryDirectory() as d:
        csv = Path(d) / "big.csv"
        with open(csv, "w") as fh:
            fh.write(",".join(f"{k} [Nm]" if k != "time_s" else "time_s [s]" for k in cols) + "\n")
            block = np.column_stack(list(cols.values()))
            for lo in range(0, n, 100_000):
                np.savetxt(fh, block[lo : lo + 100_000], delimiter=",", fmt="%.9g")
        mf4 = Path(d) / "big.mf4"
        mdf = MDF(version="4.10")
        mdf.append([Signal(cols[k], cols["time_s"], name=k, unit="Nm") for k in cols if k != "time_s"])
        mdf.save(mf4, overwrite=True)
        mdf.close()
        for path in (csv, mf4):
            size_mb = path.stat().st_size / 1e6
            r = _run_child(_parse_in_child, (str(path), path.name), limit_s)
            if "error" in r:
                print(f"parse {path.suffix:8s} {size_mb:7.1f} MB   {r['error']}")
            else:
                print(
                    f"parse {path.suffix:8s} {size_mb:7.1f} MB {r['time_s']:7.2f} s {r['peak_mb']:7.0f} MB peak   "
                    f"{r['rows']:,d} rows x {r['channels']} channels"
                )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--lengths", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    ap.add_argument("--methods", nargs="+", default=["ss", "tf", "hw", "narx"])
    ap.add_argument("--peers", default=None, help="python of a venv with nfoursid and sysidentpy")
    ap.add_argument("--limit-s", type=float, default=120.0, help="a fit still running after this is stopped and reported")
    ap.add_argument("--no-files", action="store_true", help="skip the 100 MB parse benchmark")
    ap.add_argument("--no-fits", action="store_true", help="only the parse benchmark")
    args = ap.parse_args()
    # identify() runs with one BLAS thread (engine_core._blas); the load says how shared the machine is
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at the start")
    if args.no_fits:
        bench_files(args.limit_s)
        return
    base = _run_child(_baseline_in_child, (), 60)
    print(
        f"native 1 kHz, no decimation; idle process with the identification imports: {base.get('peak_mb', float('nan')):.0f} MB"
    )
    print(f"{'method':22s} {'samples':>9s} {'time':>11s} {'peak RSS':>12s}")
    for n in args.lengths:
        ref: dict[str, Any] | None = None
        for method in args.methods:
            r = _run_child(_fit_in_child, (method, n), args.limit_s)
            print(_row(f"engine_core {method}", n, r, ref if method != "ss" else None), flush=True)
            if method == "ss":
                ref = r
        if args.peers:
            for which in ("nfoursid", "sysidentpy"):
                print(_row(which, n, _peer(args.peers, which, n, args.limit_s), ref), flush=True)
    if not args.no_files:
        bench_files(args.limit_s)


if __name__ == "__main__":
    sys.exit(main())
