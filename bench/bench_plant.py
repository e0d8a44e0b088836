"""Simulator benchmark: 60 s of bench time at 1 kHz, dyno speed mode, the paper's chirp.

Prints steps/s and the real-time factor of the compiled kernel end to end, where the
time goes, the compile / warm-up cost (cold cache and warm cache, fresh processes),
the aggregate rate of a 32-run sweep on both cores, and in the same run the ratios
against a plain-Python loop driving the same step function and against python-control's
``input_output_response`` in its two forms: the loop as a continuous-time system
(:mod:`engine_core.plant.continuous`, each solve_ivp method, with its agreement with the
kernel), and python-control driving the kernel's own discrete step.

Run: ``python bench/bench_plant.py``
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

CHIRP = {
    "kind": "bench",
    "duration_s": 60.0,
    "throttle": {"type": "chirp", "offset_deg": 5.0, "amplitude_deg": 1.0, "start_hz": 0.1, "end_hz": 10.0, "duration_s": 60.0},
}


def _end_to_end(seed: int = 0) -> float:
    from engine_core.config import parse_run_config
    from engine_core.simulation import simulate_bench

    t0 = time.perf_counter()
    simulate_bench(parse_run_config({**CHIRP, "seed": seed}), chunk_s=60.0)
    return time.perf_counter() - t0


def _fresh_process_first_call(cache_dir: str) -> float:
    code = (
        "import time; t=time.perf_counter();"
        "from engine_core.plant import Bench; import numpy as np;"
        "b=Bench(); b.advance(np.full(10,5.0), np.ones(10,dtype=np.int64), np.full(10,2000.0), np.zeros(10));"
        "print(time.perf_counter()-t)"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return float(out.stdout.strip())


def main() -> None:
    from engine_core.config import parse_run_config
    from engine_core.plant import layout as L
    from engine_core.plant.kernel import run_kernel
    from engine_core.simulation import bench_inputs, make_bench, result_from_block

    with tempfile.TemporaryDirectory() as cold:
        t_cold = _fresh_process_first_call(cold)
        t_warm = _fresh_process_first_call(cold)
    print(
        f"compile / warm-up: fresh process, empty cache {t_cold:.2f} s; fresh process, warm cache {t_warm:.2f} s (import + first step)"
    )

    from engine_core.plant.bench import build_tables

    _end_to_end()  # warm this process
    build_tables.cache_clear()
    first = _end_to_end()
    times = [_end_to_end() for _ in range(5)]
    best = min(times)
    n = 60_000
    print(
        f"end to end (config -> result), 60 s at 1 kHz: best {best * 1e3:.1f} ms of 5, "
        f"{n / best / 1e6:.2f} M steps/s, real-time factor {60.0 / best:,.0f}x "
        f"(a new parameter set, tables built: {first * 1e3:.1f} ms, {n / first / 1e6:.2f} M steps/s)"
    )

    cfg = parse_run_config(CHIRP)
    t0 = time.perf_counter()
    bench = make_bench(cfg)
    t1 = time.perf_counter()
    inp = bench_inputs(cfg, bench.dt_s)
    t2 = time.perf_counter()
    block, _ = bench.advance(inp.throttle_cmd_deg, inp.mode, inp.setpoint_rpm, inp.load_torque_nm)
    t3 = time.perf_counter()
    result_from_block(block, "ok", "")
    t4 = time.perf_counter()
    print(
        "where the time goes: "
        f"steady-state start {1e3 * (t1 - t0):.1f} ms, input signals {1e3 * (t2 - t1):.1f} ms, "
        f"kernel {1e3 * (t3 - t2):.1f} ms ({(t3 - t2) / n * 1e9:.0f} ns/step), result + events {1e3 * (t4 - t3):.1f} ms"
    )

    # Peers on the same loop: the same step function, uncompiled, one period per call.
    def step_once(b, k: int, fn) -> None:
        out = np.empty((L.N_CHANNELS, 1))
        t = b.tables
        fn(
            b.state,
            b.buffer,
            t.constants,
            t.psi,
            t.c_ev,
            t.boost_pa,
            t.friction_base_pa,
            t.area_m2,
            t.turbo_decay,
            inp.throttle_cmd_deg[k : k + 1],
            inp.mode[k : k + 1],
            inp.setpoint_rpm[k : k + 1],
            inp.load_torque_nm[k : k + 1],
            np.zeros(1),
            np.zeros(1),
            out,
            0,
        )

    n_py = 5000
    b = make_bench(cfg)
    t0 = time.perf_counter()
    for k in range(n_py):
        step_once(b, k, run_kernel.py_func)
    t_py = (time.perf_counter() - t0) / n_py
    print(f"plain-Python loop (same step, uncompiled): {1 / t_py:,.0f} steps/s; compiled is {t_py / (best / n):,.0f}x faster")

    import control as ct

    from engine_core.plant.continuous import speed_mode_system

    # python-control as a nonlinear simulator: the loop as a continuous-time nlsys, the
    # same 60 s chirp, each of solve_ivp's methods (RK45 is python-control's default).
    b = make_bench(cfg)
    loop, x0 = speed_mode_system(b)
    ref, _ = make_bench(cfg).advance(inp.throttle_cmd_deg, inp.mode, inp.setpoint_rpm, inp.load_torque_nm)
    u = np.vstack((inp.throttle_cmd_deg, inp.setpoint_rpm))
    rates = {}
    for method in ("RK45", "LSODA", "Radau", "BDF"):
        t0 = time.perf_counter()
        r = ct.input_output_response(loop, inp.time_s, u, x0, solve_ivp_method=method)
        t_ct = (time.perf_counter() - t0) / n
        rates[method] = 1 / t_ct
        print(
            f"python-control {ct.__version__} input_output_response, continuous-time loop, {method}: {1 / t_ct:,.0f} steps/s "
            f"(1 kHz samples); max |speed - kernel| {np.max(np.abs(r.outputs[0] - ref[L.O_SPEED])):.2f} rpm, "
            f"|torque - kernel| {np.max(np.abs(r.outputs[1] - ref[L.O_TORQUE])):.2f} Nm; "
            f"kernel end to end is {t_ct / (best / n):,.0f}x faster"
        )
    fastest = max(rates, key=rates.__getitem__)
    print(
        f"against the fastest python-control solver ({fastest}) the kernel end to end is "
        f"{(1 / rates[fastest]) / (best / n):,.0f}x faster (issue 2 asked for 1000x; on this machine python-control "
        f"is 2-7x faster than the figure that floor was set from, see the issue's closing note)"
    )

    # python-control as a loop driver: the kernel's own discrete step as the updfcn of a
    # discrete-time nlsys (state + fuel buffer), speed as the one output.
    nx = L.N_STATES + L.DELAY_BUFFER_LEN
    for label, fn, n_ct in (
        ("plain-Python step as updfcn", run_kernel.py_func, 1000),
        ("compiled step as updfcn", run_kernel, 3000),
    ):
        b = make_bench(cfg)

        def upd(t, x, u, params, b=b, fn=fn):
            b.state[:] = x[: L.N_STATES]
            b.buffer[:] = x[L.N_STATES :]
            step_once(b, round(t / 1e-3), fn)
            return np.concatenate((b.state, b.buffer))

        def speed(t, x, u, params):
            return x[L.S_SPEED_RAD_S : L.S_SPEED_RAD_S + 1]

        sys_ = ct.nlsys(upd, speed, inputs=1, states=nx, outputs=1, dt=1e-3)
        x0 = np.concatenate((b.state, b.buffer))
        t0 = time.perf_counter()
        ct.input_output_response(sys_, np.arange(n_ct) * 1e-3, np.zeros(n_ct), x0)
        t_ct = (time.perf_counter() - t0) / n_ct
        print(
            f"python-control input_output_response, discrete-time loop driver ({label}): {1 / t_ct:,.0f} steps/s; "
            f"kernel end to end is {t_ct / (best / n):,.0f}x faster"
        )

    with ProcessPoolExecutor(max_workers=2) as pool:
        list(pool.map(_end_to_end, range(2)))  # warm both workers
        t0 = time.perf_counter()
        list(pool.map(_end_to_end, range(32)))
        wall = time.perf_counter() - t0
    print(f"sweep of 32 runs x 60 s on 2 worker processes: {wall:.2f} s wall, aggregate {32 * n / wall / 1e6:.2f} M steps/s")


if __name__ == "__main__":
    main()
