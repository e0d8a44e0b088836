"""The paper pipeline end to end, plus the cruise trade-offs the issue asks to report.

Prints: the `paper` run's wall time (warm process; warm-up separately), its stage
timings (the design split into identification, tuning and the combined-loop checks; the
robustness study's 33 runs on one thread against a pool of 2 threads); the DOB Q-cutoff trade-off with 0.5 rpm of encoder noise; load *steps* for
every controller; the single vs scheduled G_idsm comparison (Ms and deviation).

Run: ``python bench/bench_paper.py``
"""

from __future__ import annotations

import subprocess
import sys
import time


def main() -> None:
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-c", "import engine_core.runs, engine_core.studies; from engine_core.plant import Bench; Bench()"],
        check=True,
    )
    print(f"warm-up (fresh process: imports + compiled-kernel cache load): {time.perf_counter() - t0:.2f} s")

    from engine_core.config import (
        PAPER_RAMP_DOWN,
        PAPER_RAMP_UP,
        CruiseDesignConfig,
        DobConfig,
        NoiseConfig,
        PaperConfig,
        StepsLoad,
    )
    from engine_core.control.cruise import design_cruise, simulate_cruise
    from engine_core.paper_report import paper_table_text
    from engine_core.studies import paper_study

    t0 = time.perf_counter()
    summary, *_ = paper_study(PaperConfig(kind="paper"))
    wall = time.perf_counter() - t0
    print(paper_table_text(summary))
    print(
        f"paper run wall time: {wall:.2f} s (floor 5 s, goal 3 s, one process); stages: "
        + ", ".join(f"{k} {v:.2f} s" for k, v in summary["timings_s"].items())
    )
    de = summary["design"]["elapsed_s"]
    print("  cruise design: " + ", ".join(f"{k} {v:.2f} s" for k, v in de.items()))

    from engine_core.control.robustness import robustness_study

    clean = design_cruise(CruiseDesignConfig())
    for workers in (1, 2):
        t0 = time.perf_counter()
        robustness_study(clean, workers=workers)
        print(f"robustness study, {workers} thread{'s' if workers > 1 else ''}: {time.perf_counter() - t0:.2f} s")

    print("\nQ-cutoff trade-off, gain scheduling + unmeasurable-load DOB, 0.5 rpm encoder noise (max dev / RMSE rpm):")
    noisy = design_cruise(CruiseDesignConfig(noise=NoiseConfig(speed_noise_rpm=0.5)))
    known = {p.throttle_deg: (p.ss_model, p.tf_model, p.identification) for p in noisy.points}
    for qc in (3.0, 5.0, 10.0, 20.0):
        d = design_cruise(
            CruiseDesignConfig(noise=NoiseConfig(speed_noise_rpm=0.5), dob=DobConfig(q_cutoff_hz=qc)), identified=known
        )
        cells = []
        for load in (PAPER_RAMP_UP, PAPER_RAMP_DOWN):
            _, m = simulate_cruise(d, "gain_scheduled_dob", load, seed=1)
            cells.append(f"{m['max_deviation_rpm']:6.2f} / {m['rmse_rpm']:5.2f}")
        ms = ", ".join(f"{x:.2f}" for x in d.observer_ms["scheduled"])
        print(f"  Q {qc:4.0f} Hz: ramp up {cells[0]}, ramp down {cells[1]}; combined-loop Ms per point [{ms}]")

    print("\nLoad steps 20 -> 50 Nm at 2 s, -> 30 Nm at 12 s (max dev / RMSE / recovery to ±5 rpm):")
    steps = StepsLoad(type="steps", initial_nm=20.0, steps=[(2.0, 50.0), (12.0, 30.0)])
    for kind in ("fixed_pid", "gain_scheduled", "gain_scheduled_dob", "gain_scheduled_dob_measured"):
        _, m = simulate_cruise(clean, kind, steps, duration_s=22.0)
        print(f"  {kind:<30s} {m['max_deviation_rpm']:6.2f} rpm / {m['rmse_rpm']:5.2f} rpm / {m['recovery_time_s']:5.2f} s")

    print("\nG_idsm for the DOB: single 5 deg model vs one per scheduling point:")
    for model in ("single", "scheduled"):
        cfg = CruiseDesignConfig(dob=DobConfig(model=model))
        d = design_cruise(cfg, identified={p.throttle_deg: (p.ss_model, p.tf_model, p.identification) for p in clean.points})
        cells = []
        for load in (PAPER_RAMP_UP, PAPER_RAMP_DOWN):
            _, m = simulate_cruise(d, "gain_scheduled_dob", load)
            cells.append(f"{m['max_deviation_rpm']:.2f} / {m['rmse_rpm']:.2f}")
        ms = ", ".join(f"{x:.2f}" for x in d.observer_ms[model])
        print(f"  {model:<9s}: Ms at 3/5/10 deg [{ms}] (PID alone 1.50); ramp up {cells[0]}, ramp down {cells[1]} rpm")


if __name__ == "__main__":
    main()
