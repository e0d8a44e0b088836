"""Robustness study: controllers designed on the nominal plant, run on perturbed ones.

Each scenario changes one thing the design did not see (plant parameters through
:class:`~engine_core.config.PlantConfig`, encoder noise, the load shape, the speed
set-point); the design itself is never redone.  Scenarios are independent runs and the
compiled cruise loop releases the GIL (:mod:`~engine_core.control.cruise_loop`), so a pool
of threads runs them side by side in the caller's process (``workers > 1``): no worker
start-up, no pickled design, no second copy of the compiled kernels.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

from engine_core.config import PAPER_RAMP_UP, LoadProfile, NoiseConfig, PlantConfig, StepsLoad
from engine_core.control.cruise import CONTROLLER_LABELS, CruiseDesign, simulate_cruise

#: Controllers compared (the paper's three).
ROBUSTNESS_CONTROLLERS = ("gain_scheduled", "gain_scheduled_dob", "fixed_pid")
#: Simulated time of each run [s]: the paper's ramp (2-12 s) plus 4 s to recover.
ROBUSTNESS_DURATION_S = 16.0
#: The load step scenario: 20 -> 50 Nm at 2 s.
LOAD_STEP = StepsLoad(type="steps", initial_nm=20.0, steps=[(2.0, 50.0)])
#: The second speed set-point's distance from the design speed [rpm]: the design's models, run 500 rpm
#: higher (lower when that would pass :data:`SECOND_SPEED_MAX_RPM`).
SECOND_SPEED_OFFSET_RPM = 500.0
#: Highest second set-point [rpm]: the cruise speed range's top (3500 rpm) less the 500 rpm the ramps
#: need below the dyno's braking limit (about 4140 rpm).
SECOND_SPEED_MAX_RPM = 3500.0


def second_speed_rpm(design_speed_rpm: float) -> float:
    """The robustness study's second speed set-point for a design at ``design_speed_rpm``."""
    up = design_speed_rpm + SECOND_SPEED_OFFSET_RPM
    return up if up <= SECOND_SPEED_MAX_RPM else design_speed_rpm - SECOND_SPEED_OFFSET_RPM


@dataclass(frozen=True)
class Scenario:
    """One perturbation of the nominal run."""

    name: str
    description: str
    plant: PlantConfig | None = None
    noise: NoiseConfig | None = None
    load: LoadProfile = PAPER_RAMP_UP
    speed_rpm: float | None = None


def _scaled(plant: PlantConfig, *, inertia: float = 1.0, friction: float = 1.0, delay: float = 1.0) -> PlantConfig:
    shaft = plant.shaft.model_copy(
        update={
            "inertia_kgm2": plant.shaft.inertia_kgm2 * inertia,
            "friction_nms_per_rad": plant.shaft.friction_nms_per_rad * friction,
        }
    )
    engine = plant.engine.model_copy(
        update={
            "aux_friction_factor": plant.engine.aux_friction_factor * friction,
            "induction_to_power_deg": plant.engine.induction_to_power_deg * delay,
        }
    )
    return plant.model_copy(update={"shaft": shaft, "engine": engine})


def scenarios(plant: PlantConfig, speed_rpm: float) -> tuple[Scenario, ...]:
    """The study's scenarios around ``plant`` and ``speed_rpm`` (the design's)."""
    second = second_speed_rpm(speed_rpm)
    return (
        Scenario("nominal", "the design's plant, paper ramp 10 -> 70 Nm"),
        Scenario("inertia_-20", "shaft inertia -20 %", plant=_scaled(plant, inertia=0.8)),
        Scenario("inertia_+20", "shaft inertia +20 %", plant=_scaled(plant, inertia=1.2)),
        Scenario("friction_-20", "shaft and engine friction -20 %", plant=_scaled(plant, friction=0.8)),
        Scenario("friction_+20", "shaft and engine friction +20 %", plant=_scaled(plant, friction=1.2)),
        Scenario("delay_-50", "induction-to-power delay -50 %", plant=_scaled(plant, delay=0.5)),
        Scenario("delay_+50", "induction-to-power delay +50 %", plant=_scaled(plant, delay=1.5)),
        Scenario("noise_0.5", "0.5 rpm encoder noise", noise=NoiseConfig(speed_noise_rpm=0.5)),
        Scenario("noise_2", "2 rpm encoder noise", noise=NoiseConfig(speed_noise_rpm=2.0)),
        Scenario("load_step", "load step 20 -> 50 Nm at 2 s", load=LOAD_STEP),
        Scenario(
            "speed_second",
            f"speed set-point {second:g} rpm (models of the design's {speed_rpm:g} rpm)",
            speed_rpm=second,
        ),
    )


def _run(design: CruiseDesign, sc: Scenario, kind: str, seed: int) -> dict[str, Any]:
    _, m = simulate_cruise(
        design, kind, sc.load, duration_s=ROBUSTNESS_DURATION_S, seed=seed, plant=sc.plant, noise=sc.noise, speed_rpm=sc.speed_rpm
    )
    return {
        k: m[k]
        for k in (
            "max_deviation_rpm",
            "rmse_rpm",
            "recovery_time_s",
            "recovered",
            "max_throttle_rate_deg_per_s",
            "rate_limited_fraction",
            "status",
        )
    }


#: Share of a run's control steps at the throttle's rate limit above which the study explains the row.
RATE_LIMITED_NOTE_FRACTION = 0.05


def _notes(table: dict[str, Any], design: CruiseDesign) -> list[str]:
    """One sentence per (scenario, controller) whose throttle rode its rate limit, the cause of its deviation."""
    notes = []
    for sc in table.values():
        for kind, r in sc["controllers"].items():
            if r["rate_limited_fraction"] >= RATE_LIMITED_NOTE_FRACTION:
                notes.append(
                    f"{sc['description']}, {CONTROLLER_LABELS.get(kind, kind)}: the throttle command moved at its "
                    f"{design.config.throttle_rate_deg_per_s:g} deg/s rate limit for {100 * r['rate_limited_fraction']:.0f} % "
                    "of the run: the limiter, not the linear loop, sets this row's deviation (with encoder noise, the "
                    "controller passes the noise to the throttle and the limiter turns it into a slow speed wander)."
                )
    return notes


def robustness_study(
    design: CruiseDesign,
    *,
    seed: int = 0,
    workers: int = 1,
    controllers: tuple[str, ...] = ROBUSTNESS_CONTROLLERS,
    progress: Callable[[float, str], None] | None = None,
) -> dict[str, Any]:
    """Run every scenario for every controller; ``workers > 1`` uses a pool of that many threads."""
    scs = scenarios(design.config.plant, design.config.speed_rpm)
    jobs = [(sc, kind) for sc in scs for kind in controllers]
    results: list[dict[str, Any]] = []
    if workers > 1:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(_run, design, sc, kind, seed) for sc, kind in jobs]
            for j, f in enumerate(futures):
                if progress is not None:
                    progress(j / len(futures), f"robustness: {jobs[j][0].name} {jobs[j][1]}")
                results.append(f.result())
    else:
        for j, (sc, kind) in enumerate(jobs):
            if progress is not None:
                progress(j / len(jobs), f"robustness: {sc.name} {kind}")
            results.append(_run(design, sc, kind, seed))
    table: dict[str, Any] = {sc.name: {"description": sc.description, "controllers": {}} for sc in scs}
    for (sc, kind), r in zip(jobs, results, strict=True):
        table[sc.name]["controllers"][kind] = r
    at_points, between = design.controller_ms(), design.controller_ms(between_points=True) if len(design.points) > 1 else {}
    return {
        "duration_s": ROBUSTNESS_DURATION_S,
        "controllers": list(controllers),
        "scenarios": table,
        "controller_ms": {k: at_points[k] for k in controllers},  # at the scheduling points
        "controller_ms_between_points": {k: between.get(k) for k in controllers} if between else None,
        "notes": _notes(table, design),
    }
