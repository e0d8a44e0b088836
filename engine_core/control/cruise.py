"""Gain-scheduled cruise control with an optional disturbance observer (paper §6-7).

Design: identify a state-space model (and a minimum-phase TF for the observer) at each
scheduling throttle with the closed-loop identification pipeline, tune one PID per
point for load rejection under ``Ms <= ms_max``, and a single fixed PID at one point
under the same bound.  Every model passes the quality gate first
(:mod:`~engine_core.control.model_gate`); every controller's loop is checked at and
between the points (:mod:`~engine_core.control.combined_loop`).  Run: the dyno switches to torque mode and applies the load
profile; the controller holds the speed through the throttle at 1 kHz (compiled with the
bench: :mod:`~engine_core.control.cruise_loop`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.optimize

from engine_core.config import (
    BenchConfig,
    ConstantThrottle,
    CruiseDesignConfig,
    DynoConfig,
    IdentificationConfig,
    InitialConfig,
    LoadProfile,
    NoiseConfig,
    PlantConfig,
)
from engine_core.control.combined_loop import CombinedLoopCheck, check_point, check_schedule
from engine_core.control.cruise_controller import CruiseController
from engine_core.control.cruise_loop import simulate_cruise_loop
from engine_core.control.cruise_metrics import cruise_metrics
from engine_core.control.disturbance_observer import ObserverDesign, combined_loop_response, design_observer, slow_pair_rad_s
from engine_core.control.gain_schedule import GainSchedule
from engine_core.control.loop import LoopReport, SpeedLoopPlant, analyse_pid, finite_or_none, ms_text, pid_response
from engine_core.control.model_gate import fit_floor_percent, require_design_quality
from engine_core.control.pid import PIDGains
from engine_core.control.tuning import fine_grid, tune_pid
from engine_core.identification.base import IdentifiedModel, model_from_dict
from engine_core.identification.experiment import run_identification
from engine_core.plant.bench import build_tables, engine_steady_state
from engine_core.plant.params import BenchParams, LimitParams, SensorParams
from engine_core.simulation import SimulationResult, load_signal

RPM_TO_RAD_S = math.pi / 30.0


@dataclass(frozen=True)
class SchedulingPoint:
    """One scheduling throttle: its models, tuned PID and loop robustness."""

    throttle_deg: float
    ss_model: IdentifiedModel
    tf_model: IdentifiedModel
    gains: PIDGains
    report: LoopReport
    identification: dict[str, Any]


#: Display names of the controller kinds (tables, plots).
CONTROLLER_LABELS: dict[str, str] = {
    "fixed_pid": "Fixed PID",
    "gain_scheduled": "GS PID",
    "gain_scheduled_dob": "GS PID + DOB",
    "gain_scheduled_dob_measured": "GS PID + DOB (measured load)",
    "gain_scheduled_matched_ms": "GS PID at the DOB's Ms",
}


@dataclass(frozen=True)
class CruiseDesign:
    """Everything the cruise controllers need, designed once per configuration.

    ``matched`` is the gain schedule retuned alone to each point's combined-loop Ms of
    PID + DOB (the fair comparison of the observer against a PID of equal robustness);
    ``checks`` holds the combined-loop checks of each controller kind at and between the
    scheduling points (:mod:`engine_core.control.combined_loop`).
    """

    config: CruiseDesignConfig
    points: tuple[SchedulingPoint, ...]
    schedule: GainSchedule
    fixed_gains: PIDGains
    fixed_report: LoopReport
    observers: dict[str, tuple[ObserverDesign, ...]]
    observer_ms: dict[str, list[float]]
    elapsed_s: dict[str, float] = field(default_factory=dict)
    loop_bode: list[dict[str, dict[str, list[float]]]] = field(default_factory=list)
    matched: GainSchedule | None = None
    matched_reports: tuple[LoopReport, ...] = ()
    checks: dict[str, tuple[CombinedLoopCheck, ...]] = field(default_factory=dict)
    gates: tuple[dict[str, Any], ...] = ()

    def controller_ms(self, *, between_points: bool = False) -> dict[str, float | None]:
        """The worst Ms of each controller kind at its scheduling points (``None``: a loop is unstable).

        With ``between_points``: on the interpolated grid, each grid controller on both neighbouring models.
        """
        out = {"fixed_pid": self.fixed_report.ms}
        for kind, checks in self.checks.items():
            out[kind] = max(c.ms for c in checks if c.on_grid != between_points)
        out.setdefault("gain_scheduled", max(p.report.ms for p in self.points))
        out["gain_scheduled_dob_measured"] = out["gain_scheduled"]  # a measured-load DOB is feed-forward: the loop is the PID's
        return {kind: finite_or_none(ms) for kind, ms in out.items()}

    def controller_unstable(self, *, between_points: bool = False) -> dict[str, int]:
        """How many of each controller kind's checked loops are unstable (where :meth:`controller_ms` is ``None``)."""
        out = {"fixed_pid": int(not self.fixed_report.stable)}
        for kind, checks in self.checks.items():
            out[kind] = sum(not c.stable for c in checks if c.on_grid != between_points)
        out.setdefault("gain_scheduled", sum(not p.report.stable for p in self.points))
        out["gain_scheduled_dob_measured"] = out["gain_scheduled"]
        return out

    def flagged(self) -> list[str]:
        """One line per checked loop above its bound or unstable."""
        lines = []
        for kind, checks in self.checks.items():
            for c in checks:
                if c.flagged:
                    where = f"{c.throttle_deg:g} deg" + (
                        "" if c.on_grid else f" (interpolated, on the {c.model_throttle_deg:g} deg model)"
                    )
                    lines.append(f"{CONTROLLER_LABELS[kind]} at {where}: Ms {ms_text(c.ms)}")
        return lines

    def ms_bound(self, kind: str) -> float:
        """The stated Ms bound a controller kind's checked loops are held to (the flag threshold)."""
        return self.config.ms_max if kind == "gain_scheduled" else self.config.dob.combined_ms_max

    def warnings(self, controllers: Iterable[str]) -> list[str]:
        """One headline per controller kind of ``controllers`` with a checked loop above its bound or unstable.

        Each names how many of its checked loops are flagged, the bound, how many are unstable
        and the worst one; the per-loop lines are :meth:`flagged`.  The run still succeeds: these
        say that the design does not meet its own bound everywhere it was checked.
        """
        lines = []
        for kind in controllers:
            checks = self.checks.get(kind, ())
            bad = [c for c in checks if c.flagged]
            if not bad:
                continue
            worst = max(bad, key=lambda c: (not c.stable, c.ms))
            where = f"{worst.throttle_deg:g} deg" + (
                "" if worst.on_grid else f" (interpolated, on the {worst.model_throttle_deg:g} deg model)"
            )
            n_unstable = sum(not c.stable for c in bad)
            lines.append(
                f"{CONTROLLER_LABELS[kind]}: {len(bad)} of {len(checks)} checked loops above the stated bound "
                f"Ms <= {self.ms_bound(kind):.2f}"
                + (f" ({n_unstable} unstable)" if n_unstable else "")
                + f", worst Ms {ms_text(worst.ms)} at {where}"
            )
        return lines

    def summary(self) -> dict[str, Any]:
        """JSON-ready table of the design (gains, margins, Ms, poles, observer, checks)."""
        dob_key = self.config.dob.model
        dob_checks = {c.throttle_deg: c for c in self.checks.get("gain_scheduled_dob", ()) if c.on_grid}
        return {
            "points": [
                {
                    "throttle_deg": p.throttle_deg,
                    "model_source": p.identification.get("source", "identified"),
                    "model_ids": p.identification.get("model_ids", []),
                    "gains": p.gains.__dict__,
                    "loop": p.report.to_dict(),
                    "ss_fit_percent_steps": p.identification["methods"]["ss"].get("fit_percent_steps"),
                    "tf_fit_percent_steps": p.identification["methods"]["tf"].get("fit_percent_steps"),
                    "ss_zeros": p.identification["methods"]["ss"].get("zeros"),
                    "ms_with_dob_single": finite_or_none(self.observer_ms["single"][j]),
                    "ms_with_dob_scheduled": finite_or_none(self.observer_ms["scheduled"][j]),
                    "ms_with_dob": finite_or_none(self.observer_ms[dob_key][j]),
                    "dob_stable": dob_checks[p.throttle_deg].stable if p.throttle_deg in dob_checks else None,
                    "dob_flagged": dob_checks[p.throttle_deg].flagged if p.throttle_deg in dob_checks else None,
                    "matched_gains": self.matched.gains[j].__dict__ if self.matched else None,
                    "matched_ms": finite_or_none(self.matched_reports[j].ms) if self.matched_reports else None,
                    "effective_damping_nms_per_rad": p.identification.get("effective_damping_nms_per_rad"),
                    "hand_edited": bool(p.identification.get("hand_edited", False)),
                    "gate": self.gates[j] if self.gates else None,
                    "loop_bode": self.loop_bode[j] if self.loop_bode else None,
                }
                for j, p in enumerate(self.points)
            ],
            "fixed_pid": {
                "throttle_deg": self.config.fixed_throttle_deg,
                "gains": self.fixed_gains.__dict__,
                "loop": self.fixed_report.to_dict(),
            },
            "ms_max": self.config.ms_max,
            "combined_ms_max": self.config.dob.combined_ms_max,
            "controller_ms": self.controller_ms(),
            "controller_ms_between_points": self.controller_ms(between_points=True) if len(self.points) > 1 else None,
            "checks": {k: [c.to_dict() for c in v] for k, v in self.checks.items()},
            "flagged": self.flagged(),
            "off_grid_rule": self.schedule.rule,
            "dob": {k: [o.to_dict() for o in v] for k, v in self.observers.items()},
            "elapsed_s": self.elapsed_s,
        }


def _identify_point(
    cfg: CruiseDesignConfig, throttle_deg: float, seed: int
) -> tuple[IdentifiedModel, IdentifiedModel, dict[str, Any]]:
    idc = IdentificationConfig(
        kind="identification",
        speed_rpm=cfg.speed_rpm,
        throttle_deg=throttle_deg,
        methods=["ss", "tf"],
        validation=["steps"],
        plant=cfg.plant,
        noise=cfg.noise,
        seed=seed,
    )
    res = run_identification(idc)
    models = {m["method"]: model_from_dict(m["model"]) for m in res["models"]}
    return models["ss"], models["tf"], res["summary"]


def _observer_for(tf_model: IdentifiedModel, kind: str, cfg: CruiseDesignConfig, gains: PIDGains) -> ObserverDesign:
    sys_tf = tf_model.to_control()  # type: ignore[attr-defined]
    num = np.asarray(sys_tf.num[0][0], dtype=float)
    den = np.asarray(sys_tf.den[0][0], dtype=float)
    return design_observer(
        num,
        den,
        kind=kind,  # type: ignore[arg-type]
        q_cutoff_hz=cfg.dob.q_cutoff_hz,
        q_order=cfg.dob.q_order,
        shaft=cfg.plant.to_params().shaft,
        delay_s=float(getattr(tf_model, "delay_s", 0.0)),
        # A measured-load DOB is feed-forward: it needs the model's true DC gain, so no
        # slow pair is cancelled (the PID's integral does not sit behind it).
        slow_pair_rad_s=slow_pair_rad_s(gains) if kind == "unmeasured" else 0.0,
    )


def _gate(
    cfg: CruiseDesignConfig,
    a: float,
    known: tuple[IdentifiedModel, IdentifiedModel, dict[str, Any]],
    method: str,
    gains: PIDGains | None = None,
) -> dict[str, Any]:
    """Refuse a point whose SS model (PID tuning) or TF model (observer, as simplified for it) fails the quality gate."""
    ids = known[2].get("model_ids") or []
    k = 0 if method == "ss" else 1
    source = f"stored model {ids[k]}" if len(ids) > k else "identified by this run"
    res = require_design_quality(
        known[0] if k == 0 else known[1],
        method=method,
        point_deg=a,
        speed_rpm=cfg.speed_rpm,
        ms_max=cfg.ms_max,
        field="model_ids" if ids else "schedule_throttle_deg",
        source=source,
        slow_pair_rad_s=None if gains is None else slow_pair_rad_s(gains),
    )
    return {
        "fit_percent": res.fit_percent,
        "fit_record": res.fit_record,
        "fit_floor_percent": fit_floor_percent(cfg.ms_max),
        "slowest_pole": [res.slowest_pole.real, res.slowest_pole.imag],
        "pole_domain": res.pole_domain,
        "passed": True,
    }


def effective_damping_nms_per_rad(params: BenchParams, throttle_deg: float, speed_rpm: float, delta_rpm: float = 20.0) -> float:
    """Speed damping the shaft sees at fixed throttle: ``B - dT_engine/dw`` [Nm s/rad] (central difference, steady state)."""
    tables = build_tables(params, LimitParams(), SensorParams())
    hi = engine_steady_state(params, tables, throttle_deg, speed_rpm + delta_rpm).engine_torque_nm
    lo = engine_steady_state(params, tables, throttle_deg, speed_rpm - delta_rpm).engine_torque_nm
    return params.shaft.friction_nms_per_rad - (hi - lo) / (2.0 * delta_rpm * RPM_TO_RAD_S)


def design_cruise(
    cfg: CruiseDesignConfig,
    *,
    seed: int = 0,
    identified: dict[float, tuple[IdentifiedModel, IdentifiedModel, dict[str, Any]]] | None = None,
    progress: Callable[[float, str], None] | None = None,
) -> CruiseDesign:
    """Identify, gate, tune, schedule and check (see the module docstring).

    ``identified`` maps throttles already identified (SS model, TF model, summary) so a
    pipeline that has them does not identify twice; ``progress(fraction, message)`` is
    called before each point (it may raise to abort).  A point whose models fail the
    quality gate raises :class:`~engine_core.errors.ModelQualityError`.
    """
    t0 = time.perf_counter()
    pts = sorted(set([*cfg.schedule_throttle_deg, cfg.fixed_throttle_deg]))
    known = dict(identified or {})
    for j, a in enumerate(pts):
        if progress is not None:
            progress(0.7 * j / len(pts), f"identifying the {a:g} deg scheduling point")
        if a not in known:
            known[a] = _identify_point(cfg, a, seed + j)
    if progress is not None:
        progress(0.7, "checking the models, tuning the PIDs and observers")
    t1 = time.perf_counter()
    params = cfg.plant.to_params()
    shaft = params.shaft
    gates = {a: {"ss": _gate(cfg, a, known[a], "ss")} for a in pts}
    plants = {a: SpeedLoopPlant.from_model(known[a][0], shaft, cfg.speed_filter_hz) for a in pts}
    tuned_at = {a: tune_pid(plants[a], ms_max=cfg.ms_max, derivative=cfg.derivative) for a in pts}
    for a in pts:
        gates[a]["tf"] = _gate(cfg, a, known[a], "tf", tuned_at[a].gains)
    hand = {
        g.throttle_deg: PIDGains(g.kp_deg_per_rpm, g.ki_deg_per_rpm_s, g.kd_deg_s_per_rpm, g.derivative_filter_s)
        for g in cfg.gains
    }
    points = []
    for a in cfg.schedule_throttle_deg:
        summary = {
            **known[a][2],
            "effective_damping_nms_per_rad": effective_damping_nms_per_rad(params, a, cfg.speed_rpm),
            "hand_edited": a in hand,
        }
        gains, report = (
            (hand[a], analyse_pid(plants[a], hand[a], fine_grid(plants[a])))
            if a in hand
            else (tuned_at[a].gains, tuned_at[a].report)
        )
        points.append(SchedulingPoint(a, known[a][0], known[a][1], gains, report, summary))
    fixed = tuned_at[cfg.fixed_throttle_deg]
    t2 = time.perf_counter()
    schedule = GainSchedule(tuple(p.throttle_deg for p in points), tuple(p.gains for p in points), cfg.off_grid_rule)
    single_tf = known[cfg.fixed_throttle_deg][1]
    scheduled_kind = {
        "single": lambda p, kind: _observer_for(single_tf, kind, cfg, fixed.gains),
        "scheduled": lambda p, kind: _observer_for(p.tf_model, kind, cfg, p.gains),
    }
    observers = {
        "single": tuple(scheduled_kind["single"](p, "unmeasured") for p in points),
        "scheduled": tuple(scheduled_kind["scheduled"](p, "unmeasured") for p in points),
        # The measured-load DOB uses the same model choice as the unmeasured one.
        "measured": tuple(scheduled_kind[cfg.dob.model](p, "measured") for p in points),
    }
    point_plants = [plants[p.throttle_deg] for p in points]
    observer_ms: dict[str, list[float]] = {}
    for name in ("single", "scheduled"):
        observer_ms[name] = [
            check_point(
                pl,
                p.gains,
                [(obs, 1.0)],
                throttle_deg=p.throttle_deg,
                model_throttle_deg=p.throttle_deg,
                ms_bound=cfg.dob.combined_ms_max,
                on_grid=True,
            ).ms
            for p, pl, obs in zip(points, point_plants, observers[name], strict=True)
        ]
    dob_obs = observers[cfg.dob.model]
    # The fair comparison: the GS PID retuned alone to the Ms the DOB's combined loop ends at.
    matched_tuned = [
        tune_pid(pl, ms_max=min(max(ms, cfg.ms_max), 4.0), derivative=cfg.derivative)
        for pl, ms in zip(point_plants, observer_ms[cfg.dob.model], strict=True)
    ]
    matched = GainSchedule(schedule.throttle_deg, tuple(t.gains for t in matched_tuned), cfg.off_grid_rule)
    bound = cfg.dob.combined_ms_max
    checks = {
        "gain_scheduled": check_schedule(point_plants, schedule, None, ms_bound=cfg.ms_max * 1.001),
        "gain_scheduled_dob": check_schedule(
            point_plants, schedule, dob_obs if cfg.dob.model == "scheduled" else dob_obs[:1], ms_bound=bound
        ),
        "gain_scheduled_matched_ms": check_schedule(point_plants, matched, None, ms_bound=bound),
    }
    loop_bode = []
    for p, pl, obs in zip(points, point_plants, dob_obs, strict=True):
        w = np.geomspace(1e-1, pl.max_frequency_rad_s, 160)
        c = pid_response(p.gains, w)
        loop_bode.append(
            {
                "pid": _bode(pl.response(w) * c, w),
                "pid_dob": _bode(pl.response(w) * combined_loop_response(pl.response(w), c, [(obs, 1.0)], w), w),
            }
        )
    elapsed = {
        "identification_s": t1 - t0,
        "tuning_s": t2 - t1,
        "checks_s": time.perf_counter() - t2,
        "total_s": time.perf_counter() - t0,
    }
    return CruiseDesign(
        cfg,
        tuple(points),
        schedule,
        fixed.gains,
        fixed.report,
        observers,
        observer_ms,
        elapsed,
        loop_bode,
        matched,
        tuple(t.report for t in matched_tuned),
        checks,
        tuple(gates[p.throttle_deg] for p in points),
    )


def _bode(response: np.ndarray, omega: np.ndarray) -> dict[str, list[float]]:
    """Bode data of a loop's frequency response (rounded for storage)."""
    return {
        "frequency_hz": np.round(omega / (2.0 * np.pi), 6).tolist(),
        "magnitude_db": np.round(20.0 * np.log10(np.maximum(np.abs(response), 1e-300)), 4).tolist(),
        "phase_deg": np.round(np.degrees(np.unwrap(np.angle(response))), 3).tolist(),
    }


def balance_throttle_deg(params: BenchParams, speed_rpm: float, load_nm: float) -> float:
    """Throttle at which the engine carries ``load + B w`` at ``speed_rpm`` in steady state."""
    tables = build_tables(params, LimitParams(), SensorParams())
    need = load_nm + params.shaft.friction_nms_per_rad * speed_rpm * RPM_TO_RAD_S

    def gap(a: float) -> float:
        return engine_steady_state(params, tables, a, speed_rpm).engine_torque_nm - need

    return float(scipy.optimize.brentq(gap, 0.0, 60.0, xtol=1e-6))


def load_to_throttle_table(
    params: BenchParams, speed_rpm: float, max_throttle_deg: float, n: int = 40
) -> tuple[np.ndarray, np.ndarray]:
    """(load Nm, throttle deg) pairs of the steady state at ``speed_rpm``: the operating point a measured load implies."""
    tables = build_tables(params, LimitParams(), SensorParams())
    thr = np.linspace(0.5, max_throttle_deg, n)
    friction = params.shaft.friction_nms_per_rad * speed_rpm * RPM_TO_RAD_S
    load = np.array([engine_steady_state(params, tables, float(a), speed_rpm).engine_torque_nm - friction for a in thr])
    keep = np.concatenate(([True], np.diff(load) > 0.0))  # np.interp needs increasing abscissae
    return load[keep], thr[keep]


def simulate_cruise(
    design: CruiseDesign,
    kind: str,
    load: LoadProfile,
    *,
    duration_s: float = 30.0,
    seed: int = 0,
    band_rpm: float = 5.0,
    plant: PlantConfig | None = None,
    noise: NoiseConfig | None = None,
    speed_rpm: float | None = None,
) -> tuple[SimulationResult, dict[str, Any]]:
    """One cruise run of controller ``kind`` against ``load``; returns the result and its metrics.

    ``plant``, ``noise`` and ``speed_rpm`` override the design's (a controller designed on
    one plant and run on another: the robustness study); the design is not changed.
    """
    cfg = design.config
    plant_cfg = plant or cfg.plant
    speed = cfg.speed_rpm if speed_rpm is None else speed_rpm
    params = plant_cfg.to_params()
    load0 = float(load_signal(load, np.zeros(1))[0])
    thr0 = balance_throttle_deg(params, speed, load0)
    bench_cfg = BenchConfig(
        kind="bench",
        duration_s=duration_s,
        seed=seed,
        plant=plant_cfg,
        initial=InitialConfig(throttle_deg=thr0, speed_rpm=speed),
        dyno=DynoConfig(mode="torque", setpoint_rpm=speed, load=load),
        throttle=ConstantThrottle(value_deg=thr0),
        noise=cfg.noise if noise is None else noise,
    )
    table = (
        load_to_throttle_table(cfg.plant.to_params(), speed, cfg.max_throttle_deg)
        if kind == "gain_scheduled_dob_measured"
        else None
    )
    result = simulate_cruise_loop(bench_cfg, CruiseController(design, kind, speed, thr0, load0, 1e-3, table))
    return result, cruise_metrics(result, speed, band_rpm, cfg.max_throttle_deg, cfg.throttle_rate_deg_per_s)
