"""Gain-scheduled cruise control with an optional disturbance observer (paper §6-7).

Design: identify a state-space model (and a minimum-phase TF for the observer) at each
scheduling throttle with the closed-loop identification pipeline, tune one PID per
point for load rejection under ``Ms <= ms_max``, and a single fixed PID at one point
under the same bound.  Run: the dyno switches to torque mode and applies the load
profile; the controller holds the speed through the throttle at 1 kHz.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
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
)
from engine_core.control.disturbance_observer import DisturbanceObserver, ObserverDesign, combined_loop_response, design_observer
from engine_core.control.gain_schedule import GainSchedule
from engine_core.control.loop import LoopReport, SpeedLoopPlant, analyse_loop, pid_response
from engine_core.control.pid import ActuatorLimits, PIDGains, VelocityPID
from engine_core.control.tuning import tune_pid
from engine_core.identification.base import IdentifiedModel, model_from_dict
from engine_core.identification.experiment import run_identification
from engine_core.plant import layout as L
from engine_core.plant.bench import build_tables, engine_steady_state
from engine_core.plant.params import BenchParams, LimitParams, SensorParams
from engine_core.simulation import SimulationResult, load_signal, simulate_bench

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


@dataclass(frozen=True)
class CruiseDesign:
    """Everything the cruise controllers need, designed once per configuration."""

    config: CruiseDesignConfig
    points: tuple[SchedulingPoint, ...]
    schedule: GainSchedule
    fixed_gains: PIDGains
    fixed_report: LoopReport
    observers: dict[str, tuple[ObserverDesign, ...]]
    observer_ms: dict[str, list[float]]
    elapsed_s: dict[str, float] = field(default_factory=dict)
    loop_bode: list[dict[str, dict[str, list[float]]]] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        """JSON-ready table of the design (gains, margins, Ms, poles, observer)."""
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
                    "ms_with_dob_single": self.observer_ms["single"][j],
                    "ms_with_dob_scheduled": self.observer_ms["scheduled"][j],
                    "loop_bode": self.loop_bode[j] if self.loop_bode else None,
                }
                for j, p in enumerate(self.points)
            ],
            "fixed_pid": {"throttle_deg": self.config.fixed_throttle_deg, "gains": self.fixed_gains.__dict__, "loop": self.fixed_report.to_dict()},
            "ms_max": self.config.ms_max,
            "off_grid_rule": self.schedule.rule,
            "dob": {k: [o.to_dict() for o in v] for k, v in self.observers.items()},
            "elapsed_s": self.elapsed_s,
        }


def _identify_point(cfg: CruiseDesignConfig, throttle_deg: float, seed: int) -> tuple[IdentifiedModel, IdentifiedModel, dict[str, Any]]:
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


def _observer_for(tf_model: IdentifiedModel, kind: str, cfg: CruiseDesignConfig) -> ObserverDesign:
    sys_tf = tf_model.to_control()  # type: ignore[attr-defined]
    num = np.asarray(sys_tf.num[0][0], dtype=float)
    den = np.asarray(sys_tf.den[0][0], dtype=float)
    return design_observer(num, den, kind=kind, q_cutoff_hz=cfg.dob.q_cutoff_hz, q_order=cfg.dob.q_order,  # type: ignore[arg-type]
                           shaft=cfg.plant.to_params().shaft, delay_s=float(getattr(tf_model, "delay_s", 0.0)))


def design_cruise(
    cfg: CruiseDesignConfig,
    *,
    seed: int = 0,
    identified: dict[float, tuple[IdentifiedModel, IdentifiedModel, dict[str, Any]]] | None = None,
    progress: Callable[[float, str], None] | None = None,
) -> CruiseDesign:
    """Identify, tune and schedule (see the module docstring).

    ``identified`` maps throttles already identified (SS model, TF model, summary) so a
    pipeline that has them does not identify twice; ``progress(fraction, message)`` is
    called before each point (it may raise to abort).
    """
    t0 = time.perf_counter()
    pts = sorted(set([*cfg.schedule_throttle_deg, cfg.fixed_throttle_deg]))
    known = dict(identified or {})
    for j, a in enumerate(pts):
        if progress is not None:
            progress(0.8 * j / len(pts), f"identifying the {a:g} deg scheduling point")
        if a not in known:
            known[a] = _identify_point(cfg, a, seed + j)
    if progress is not None:
        progress(0.8, "tuning the PIDs and observers")
    t1 = time.perf_counter()
    shaft = cfg.plant.to_params().shaft
    tuned_at = {a: tune_pid(SpeedLoopPlant.from_model(known[a][0], shaft, cfg.speed_filter_hz), ms_max=cfg.ms_max, derivative=cfg.derivative)
                for a in pts}
    points = [SchedulingPoint(a, known[a][0], known[a][1], tuned_at[a].gains, tuned_at[a].report, known[a][2])
              for a in cfg.schedule_throttle_deg]
    fixed = tuned_at[cfg.fixed_throttle_deg]
    identified = known
    t2 = time.perf_counter()
    schedule = GainSchedule(tuple(p.throttle_deg for p in points), tuple(p.gains for p in points), cfg.off_grid_rule)
    single_tf = identified[cfg.fixed_throttle_deg][1]
    observers = {
        "single": tuple(_observer_for(single_tf, "unmeasured", cfg) for _ in points),
        "scheduled": tuple(_observer_for(p.tf_model, "unmeasured", cfg) for p in points),
        "measured": (_observer_for(single_tf, "measured", cfg),),
    }
    observer_ms: dict[str, list[float]] = {}
    for name in ("single", "scheduled"):
        ms = []
        for p, obs in zip(points, observers[name], strict=True):
            plant = SpeedLoopPlant.from_model(p.ss_model, shaft, cfg.speed_filter_hz)
            w = np.geomspace(1e-2, plant.max_frequency_rad_s, 3000)
            c_eq = combined_loop_response(plant.response(w), pid_response(p.gains, w), obs, w)
            ms.append(analyse_loop(plant, c_eq, w, None).ms)
        observer_ms[name] = ms
    loop_bode = []
    for p, obs in zip(points, observers[cfg.dob.model], strict=True):
        plant = SpeedLoopPlant.from_model(p.ss_model, shaft, cfg.speed_filter_hz)
        w = np.geomspace(1e-1, plant.max_frequency_rad_s, 160)
        c = pid_response(p.gains, w)
        loop_bode.append({"pid": _bode(plant.response(w) * c, w),
                          "pid_dob": _bode(plant.response(w) * combined_loop_response(plant.response(w), c, obs, w), w)})
    elapsed = {"identification_s": t1 - t0, "tuning_s": t2 - t1, "total_s": time.perf_counter() - t0}
    return CruiseDesign(cfg, tuple(points), schedule, fixed.gains, fixed.report, observers, observer_ms, elapsed, loop_bode)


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


class CruiseController:
    """The throttle controller plugged into the bench (called once per 1 ms period)."""

    def __init__(self, design: CruiseDesign, kind: str, speed_rpm: float, throttle0_deg: float, load0_nm: float, dt_s: float) -> None:
        cfg = design.config
        self.kind = kind
        self.speed_rpm = speed_rpm
        self.throttle0 = throttle0_deg
        self.load0 = load0_nm
        limits = ActuatorLimits(0.0, cfg.max_throttle_deg, cfg.throttle_rate_deg_per_s)
        self.pid = VelocityPID(dt_s, throttle0_deg, limits)
        self.limits = limits
        if kind == "fixed_pid":
            self.schedule = GainSchedule((cfg.fixed_throttle_deg,), (design.fixed_gains,), "clamp")
        else:
            self.schedule = design.schedule
        self.observers: list[DisturbanceObserver] = []
        if kind == "gain_scheduled_dob" and cfg.dob.model == "single":
            self.observers = [DisturbanceObserver(design.observers["single"][0], dt_s)]
        elif kind == "gain_scheduled_dob":
            self.observers = [DisturbanceObserver(o, dt_s) for o in design.observers["scheduled"]]
        elif kind == "gain_scheduled_dob_measured":
            self.observers = [DisturbanceObserver(design.observers["measured"][0], dt_s)]
        self.applied = throttle0_deg
        self._speed_alpha = 1.0 - math.exp(-2.0 * math.pi * cfg.speed_filter_hz * dt_s)
        self._speed_filtered = speed_rpm

    def __call__(self, time_s: float, previous: np.ndarray) -> float:
        """Throttle command [deg] from the previous sample's measurements."""
        first = math.isnan(previous[L.O_TIME])
        raw = self.speed_rpm if first else float(previous[L.O_SPEED_MEAS])
        self._speed_filtered += self._speed_alpha * (raw - self._speed_filtered)
        meas = self._speed_filtered
        # Scheduled by the applied throttle (PID output plus observer compensation): the
        # operating point the plant is actually at.
        u_pid = self.pid.step(self.speed_rpm - meas, meas, self.schedule.gains_at(self.applied))
        comp = 0.0
        if self.observers:
            if self.kind == "gain_scheduled_dob_measured":
                load = self.load0 if first else float(previous[L.O_LOAD])
                comp = self.observers[0].step(0.0, load - self.load0)
            else:
                dev_thr = self.applied - self.throttle0
                dev_w = (meas - self.speed_rpm) * RPM_TO_RAD_S
                outs = [o.step(dev_thr, dev_w) for o in self.observers]
                weights = self.schedule.weights(self.applied) if len(outs) > 1 else [1.0]
                comp = sum(w * o for w, o in zip(weights, outs, strict=True))
        self.applied = min(max(u_pid + comp, self.limits.min_deg), self.limits.max_deg)
        return self.applied


def cruise_metrics(result: SimulationResult, speed_rpm: float, load: LoadProfile, band_rpm: float, max_throttle_deg: float) -> dict[str, Any]:
    """Max deviation, reference-tracking RMSE (Eq. 27), recovery time, peak throttle, saturation time."""
    ch = result.channels
    t = ch["time_s"]
    err = ch["speed_rpm"] - speed_rpm
    start = float(getattr(load, "start_s", 0.0))
    outside = np.flatnonzero(np.abs(err) > band_rpm)
    recovery = float(t[outside[-1]] - start) if len(outside) else 0.0
    thr = ch["throttle_command_deg"]
    return {
        "max_deviation_rpm": float(np.max(np.abs(err))),
        "rmse_rpm": float(np.sqrt(np.mean(err**2))),
        "rmse_window_s": [float(t[0]), float(t[-1] + 1e-3)],
        "recovery_time_s": recovery,
        "recovered": bool(not len(outside) or outside[-1] < len(t) - 1),
        "band_rpm": band_rpm,
        "peak_throttle_deg": float(np.max(thr)),
        "saturation_time_s": float(np.sum((thr >= max_throttle_deg - 1e-9) | (thr <= 1e-9)) * 1e-3),
        "status": result.status,
    }


def simulate_cruise(
    design: CruiseDesign,
    kind: str,
    load: LoadProfile,
    *,
    duration_s: float = 30.0,
    seed: int = 0,
    band_rpm: float = 5.0,
) -> tuple[SimulationResult, dict[str, Any]]:
    """One cruise run of controller ``kind`` against ``load``; returns the result and its metrics."""
    cfg = design.config
    params = cfg.plant.to_params()
    load0 = float(load_signal(load, np.zeros(1))[0])
    thr0 = balance_throttle_deg(params, cfg.speed_rpm, load0)
    bench_cfg = BenchConfig(
        kind="bench",
        duration_s=duration_s,
        seed=seed,
        plant=cfg.plant,
        initial=InitialConfig(throttle_deg=thr0, speed_rpm=cfg.speed_rpm),
        dyno=DynoConfig(mode="torque", setpoint_rpm=cfg.speed_rpm, load=load),
        throttle=ConstantThrottle(value_deg=thr0),
        noise=cfg.noise,
    )
    controller = CruiseController(design, kind, cfg.speed_rpm, thr0, load0, 1e-3)
    result = simulate_bench(bench_cfg, controller=controller)
    return result, cruise_metrics(result, cfg.speed_rpm, load, band_rpm, cfg.max_throttle_deg)
