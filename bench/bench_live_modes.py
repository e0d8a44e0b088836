"""Live-session mode pairs: what closing a loop on the throttle costs, and the design at start.

The engine's controllers (n/T torque PI, T/n cruise controller) run once per 1 ms sample in
Python, so a closed-loop block is stepped one kernel call at a time instead of one call per
block.  Printed: the design time of ``engine_control`` on stored models (one identification
per scheduling point first, to have them), then the simulated samples per wall second of 60 s
of bench time in each mode pair, advanced in 100-sample ticks as the live loop does, and the
ratio of each to n/α (the open-loop session, the peer).  Real time needs 1000 samples/s.

Run: ``python bench/bench_live_modes.py``
"""

from __future__ import annotations

import time
from typing import Any

from engine_core.config import IdentificationConfig, LiveConfig
from engine_core.identification.experiment import run_identification
from engine_core.live import LiveSession

POINTS_DEG = (5.0, 10.0)
SECONDS = 60.0
TICK = 100


def stored_models() -> list[dict[str, Any]]:
    docs: list[dict[str, Any]] = []
    for k, a in enumerate(POINTS_DEG):
        cfg = IdentificationConfig(kind="identification", throttle_deg=a, methods=["ss", "tf"], validation=["steps"], seed=k)
        docs.extend(run_identification(cfg)["models"])
    return docs


def rate(session: LiveSession, command: dict[str, Any]) -> float:
    session.advance(200)
    if command:
        session.command(**command)
    n = round(SECONDS / 1e-3)
    t0 = time.perf_counter()
    done = 0
    while done < n:
        done += len(session.advance(TICK))
    return done / (time.perf_counter() - t0)


def main() -> None:
    t0 = time.perf_counter()
    models = stored_models()
    print(f"identification of {len(POINTS_DEG)} points (SS + TF): {time.perf_counter() - t0:.1f} s")
    rates: dict[str, float] = {}
    for kind in ("gain_scheduled", "gain_scheduled_dob"):
        ec = {
            "schedule_throttle_deg": list(POINTS_DEG),
            "fixed_throttle_deg": 5.0,
            "model_ids": [f"m{k}" for k in range(len(models))],
            "models": models,
            "speed_controller": kind,
        }
        cfg = LiveConfig(kind="live", max_duration_s=2 * SECONDS, initial={"throttle_deg": 5.0}, engine_control=ec)  # type: ignore[arg-type]
        t0 = time.perf_counter()
        session = LiveSession.start(cfg)
        print(f"design at start ({kind}, stored models): {time.perf_counter() - t0:.2f} s")
        if kind == "gain_scheduled":
            rates["n/α"] = rate(LiveSession.start(cfg), {})
            rates["n/T"] = rate(LiveSession.start(cfg), {"engine_mode": "torque", "engine_torque_nm": 70.0})
        rates[f"T/n {kind}"] = rate(session, {"dyno_mode": "torque", "engine_mode": "speed", "load_torque_nm": 40.0})
    for name, r in rates.items():
        print(f"{name:24s} {r:12.0f} samples/s  {r / 1000.0:7.1f}x real time  ratio to n/α {r / rates['n/α']:.3f}")


if __name__ == "__main__":
    main()
