"""Live-session limits: reaction time against the configured delay, and what monitoring costs.

For each reaction (safe state, e-stop) and delay, an unloaded engine (dyno torque mode, 0 Nm,
throttle 30 deg) runs up through a 3500 rpm overspeed trip level while the session is advanced
in 97-sample chunks (so chunk edges fall anywhere).  Printed per case: the first sample above
the level, the sample the limit fired on, the first sample in the safe state, and the reaction
time (first safe sample - first sample above) against the configured delay; the bound the
tests hold is delay + one 1 ms sample.  Then the cost: the session (state machine, 8 staged
limits evaluated on every sample, alarm list) against the bare kernel (``Bench.advance``) on
60 s of bench time, as a ratio measured in the same run.

Run: ``python bench/bench_live_limits.py``
"""

from __future__ import annotations

import time

import numpy as np

from engine_core.config import LiveConfig
from engine_core.live import LiveSession
from engine_core.plant import layout as L
from engine_core.plant.bench import Bench

DT = 1e-3


def reaction(reaction_kind: str, delay_s: float) -> tuple[int, int, int]:
    cfg = LiveConfig(
        max_duration_s=60.0,
        seed=1,
        noise={"speed_noise_rpm": 0.5},
        test_limits=[{"name": "overspeed", "warning": 3000.0, "trip": 3500.0, "delay_s": delay_s, "reaction": reaction_kind}],
    )
    s = LiveSession.start(cfg)
    s.advance(500)
    s.command(dyno_mode="torque", load_torque_nm=0.0, throttle_deg=30.0, confirm=True)  # unloading is the point
    while s.state == "running" and s.time_s < 30:
        s.advance(97)
    rows = s.rows()
    first = int(np.flatnonzero(rows[:, L.O_SPEED_MEAS] > 3500.0)[0])
    fired = round(next(a for a in s.alarms if a.level == "trip").time_s / DT)
    safe = fired + int(np.flatnonzero(rows[fired:, L.O_THR_CMD] == 0.0)[0])
    return first, fired, safe


def main() -> None:
    print("reaction      delay [ms]  first>level  fired  first safe  reaction [ms]  bound delay+1 sample [ms]")
    for kind in ("safe_state", "e_stop"):
        for delay_ms in (0, 1, 10, 50, 100, 250, 500):
            first, fired, safe = reaction(kind, delay_ms * 1e-3)
            react_ms = (safe - first) * DT * 1e3
            print(f"{kind:<12}  {delay_ms:>10}  {first:>11}  {fired:>5}  {safe:>10}  {react_ms:>13.0f}  {delay_ms + 1:>25}")
    n = 60_000
    s = LiveSession.start(LiveConfig(max_duration_s=120.0))
    s.advance(100)  # compile
    t0 = time.perf_counter()
    for _ in range(n // 50):
        s.advance(50)
    t_session = time.perf_counter() - t0
    b = Bench()
    args = (np.full(50, 5.0), np.full(50, L.MODE_SPEED, dtype=np.int64), np.full(50, 2000.0), np.zeros(50))
    b.advance(*args)
    t0 = time.perf_counter()
    for _ in range(n // 50):
        b.advance(*args)
    t_bench = time.perf_counter() - t0
    print("\n60 s of bench time in 50-sample chunks (the live loop's 50 ms tick):")
    print(
        f"  LiveSession.advance: {t_session * 1e3:7.1f} ms  ({n / t_session / 1e6:.2f} M samples/s, real-time factor {60 / t_session:,.0f})"
    )
    print(f"  Bench.advance      : {t_bench * 1e3:7.1f} ms  ({n / t_bench / 1e6:.2f} M samples/s)")
    print(f"  ratio session / bare kernel: {t_session / t_bench:.2f}")


if __name__ == "__main__":
    main()
