"""The paper's studies end to end, one function per study (paper §4-7).

Each returns ``(summary, channels, units, models)``; :func:`engine_core.runs.execute`
wraps them as run outcomes for the CLI and the server.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from engine_core._blas import single_blas_thread
from engine_core.config import (
    PAPER_RAMP_DOWN,
    PAPER_RAMP_UP,
    CruiseConfig,
    IdentificationConfig,
    PaperConfig,
    ValidationConfig,
)
from engine_core.control.cruise import CruiseDesign, design_cruise, simulate_cruise
from engine_core.control.robustness import robustness_study
from engine_core.control.validation import PRE_ROLL_S, validate_models
from engine_core.identification.base import IdentifiedModel, model_from_dict
from engine_core.identification.experiment import run_identification
from engine_core.paper import PAPER_FIGURES, PAPER_SPEED_RPM, comparison_notes
from engine_core.stored_models import stored_scheduling_models, stored_validation_models
from engine_core.units import unit_from_name

Progress = Callable[[float, str], None] | None
CancelCheck = Callable[[], bool] | None


class StudyCancelled(Exception):
    """Raised between stages when the caller asked to cancel."""


StudyResult = tuple[dict[str, Any], dict[str, np.ndarray], dict[str, str], list[dict[str, Any]]]


def _tick(progress: Progress, f: float, msg: str, should_cancel: CancelCheck = None) -> None:
    if should_cancel is not None and should_cancel():
        raise StudyCancelled(msg)
    if progress is not None:
        progress(f, msg)


def identify_models(
    cfg: ValidationConfig | PaperConfig,
    methods: list[str],
    throttle_deg: float,
    should_cancel: CancelCheck = None,
    progress: Callable[[float, str], None] | None = None,
) -> tuple[dict[str, IdentifiedModel], dict[str, Any], list[dict[str, Any]]]:
    """Identify ``methods`` at the operating point (the config's speed) with the default experiment.

    ``progress`` gets the identification's own fraction (0-1) and stage.
    """
    idc = IdentificationConfig(
        kind="identification",
        speed_rpm=cfg.speed_rpm,
        throttle_deg=throttle_deg,
        methods=methods,  # type: ignore[arg-type]
        plant=cfg.plant,
        noise=cfg.noise,
        seed=cfg.seed,
    )
    staged = None if progress is None else (lambda f, stage: progress(f, f"identification: {stage}"))
    res = run_identification(idc, on_progress=staged, should_cancel=should_cancel)
    if res["cancelled"]:
        raise StudyCancelled("identification")
    return {m["method"]: model_from_dict(m["model"]) for m in res["models"]}, res["summary"], res["models"]


def _overlay_channels(overlays: dict[str, dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Concatenate each sequence's overlay signals, with a ``sequence_index`` channel."""
    names = sorted({k for ov in overlays.values() for k in ov})
    out: dict[str, list[np.ndarray]] = {k: [] for k in [*names, "sequence_index"]}
    t_offset = 0.0
    for j, ov in enumerate(overlays.values()):
        n = len(ov["time_s"])
        for k in names:
            v = ov.get(k, np.full(n, np.nan))
            out[k].append(v + t_offset if k == "time_s" else v)
        out["sequence_index"].append(np.full(n, float(j)))
        t_offset += float(ov["time_s"][-1]) + 1.0
    return {k: np.concatenate(v) for k, v in out.items()}


@single_blas_thread
def validation_study(cfg: ValidationConfig, progress: Progress = None, should_cancel: CancelCheck = None) -> StudyResult:
    """Identify SS / NARX / HW at the operating point (or take stored models), then validate each in the torque loop."""
    if cfg.models or cfg.model_ids:
        models, throttle = stored_validation_models(cfg)
        model_docs: list[dict[str, Any]] = []
        ident: dict[str, Any] = {"methods": {}, "source": "stored models"}
    else:
        _tick(progress, 0.05, "identifying models", should_cancel)
        # The torque PI is tuned on the SS model: identify it even when it is not validated.
        tune_on_ss = cfg.kp_deg_per_nm is None and "ss" not in cfg.methods
        models, ident, model_docs = identify_models(
            cfg,
            [*cfg.methods, *(["ss"] if tune_on_ss else [])],
            cfg.throttle_deg,
            should_cancel,
            _design_progress(progress, should_cancel, 0.05, 0.5),
        )
        throttle = cfg.throttle_deg
    _tick(progress, 0.5, "running the torque loops", should_cancel)
    val = validate_models(
        cfg,
        models,
        throttle,
        should_cancel=should_cancel,
        validated=list(cfg.methods),
        progress=_design_progress(progress, should_cancel, 0.5, 1.0),
    )
    if val is None:
        raise StudyCancelled("closed-loop validation")
    summary = {
        "rmse": val["rmse"],
        "pi": val["pi"],
        "sequences": val["sequences"],
        "pre_roll_s": val["pre_roll_s"],
        "identification": ident["methods"],
        "model_ids": list(cfg.model_ids),
        "operating_throttle_deg": throttle,
        "comparison_notes": comparison_notes(None, cfg.speed_rpm, validation_pre_roll_s=PRE_ROLL_S),
    }
    channels = _overlay_channels(val["overlays"])
    units = _units_of(channels)
    return summary, channels, units, model_docs


def _cruise_runs(
    design: CruiseDesign,
    controllers: list[str],
    loads: dict[str, Any],
    duration_s: float,
    seed: int,
    band_rpm: float,
    progress: Progress,
    f0: float,
    f1: float,
    should_cancel: CancelCheck = None,
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    metrics: dict[str, Any] = {}
    channels: dict[str, np.ndarray] = {}
    n_total = len(controllers) * len(loads)
    k = 0
    for load_name, load in loads.items():
        metrics[load_name] = {}
        for kind in controllers:
            _tick(progress, f0 + (f1 - f0) * k / n_total, f"cruise {load_name}: {kind}", should_cancel)
            res, m = simulate_cruise(design, kind, load, duration_s=duration_s, seed=seed, band_rpm=band_rpm)
            metrics[load_name][kind] = m
            prefix = f"{load_name}__{kind}__" if len(loads) > 1 else f"{kind}__"
            channels.setdefault("time_s", res.channels["time_s"])
            n = len(channels["time_s"])
            for ch in ("speed_rpm", "throttle_command_deg", "load_torque_nm"):
                v = np.full(n, np.nan)
                v[: len(res.channels[ch])] = res.channels[ch][:n]
                channels[prefix + ch] = v
            k += 1
    return metrics, channels


def _units_of(channels: dict[str, np.ndarray]) -> dict[str, str]:
    return {k: unit_from_name(k) for k in channels}


def _design_progress(progress: Progress, should_cancel: CancelCheck, f0: float, f1: float) -> Callable[[float, str], None]:
    def report(fraction: float, message: str) -> None:
        _tick(progress, f0 + (f1 - f0) * fraction, message, should_cancel)

    return report


@single_blas_thread
def cruise_study(cfg: CruiseConfig, progress: Progress = None, should_cancel: CancelCheck = None) -> StudyResult:
    """Design the scheduled controllers and run each requested controller against the load.

    Scheduling points with stored models (``model_ids``) use them; the others are
    identified, and their SS and TF models are stored with the run.
    """
    stored = stored_scheduling_models(cfg)
    design = design_cruise(cfg, seed=cfg.seed, identified=stored, progress=_design_progress(progress, should_cancel, 0.02, 0.5))
    metrics, channels = _cruise_runs(
        design,
        list(cfg.controllers),
        {"run": cfg.load},
        cfg.duration_s,
        cfg.seed,
        cfg.band_rpm,
        progress,
        0.5,
        0.9 if cfg.robustness else 1.0,
        should_cancel,
    )
    summary = {
        "design": design.summary(),
        "metrics": with_controller_ms(metrics, design)["run"],
        "speed_rpm": cfg.speed_rpm,
        "model_ids": list(cfg.model_ids),
        "comparison_notes": comparison_notes(
            [p.identification["effective_damping_nms_per_rad"] for p in design.points], cfg.speed_rpm
        ),
        "warnings": design.warnings(cfg.controllers),
    }
    if cfg.robustness:
        summary["robustness"] = robustness_study(
            design, seed=cfg.seed, workers=2, progress=_design_progress(progress, should_cancel, 0.9, 1.0)
        )
    models = [
        {
            "name": f"{method} @ {p.throttle_deg:g} deg / {cfg.speed_rpm:g} rpm (cruise design)",
            "method": method,
            "model": model.to_dict(),
            "operating_point": {"throttle_deg": p.throttle_deg, "speed_rpm": cfg.speed_rpm},
        }
        for p in design.points
        if p.throttle_deg not in stored
        for method, model in (("ss", p.ss_model), ("tf", p.tf_model))
    ]
    return summary, channels, _units_of(channels), models


#: The paper identifies and validates at 5 deg (§4-5); its cruise design schedules 3, 5 and 10 deg.
PAPER_IDENTIFICATION_THROTTLE_DEG = 5.0
#: Controllers of the paper run, the fairness row "GS PID at the DOB's Ms" included.
PAPER_CONTROLLERS = [
    "fixed_pid",
    "gain_scheduled",
    "gain_scheduled_matched_ms",
    "gain_scheduled_dob",
    "gain_scheduled_dob_measured",
]


def with_controller_ms(metrics: dict[str, Any], design: CruiseDesign) -> dict[str, Any]:
    """Each controller's metrics with its Ms beside them.

    The worst Ms at the scheduling points (``ms``) and between them (``ms_between_points``,
    the interpolated controller on both neighbouring models); ``None`` where a checked loop is
    unstable, and ``unstable_loops`` / ``unstable_loops_between_points`` count those loops.
    """
    ms, unstable = design.controller_ms(), design.controller_unstable()
    several = len(design.points) > 1
    grid = design.controller_ms(between_points=True) if several else {}
    grid_unstable = design.controller_unstable(between_points=True) if several else {}
    return {
        load: {
            kind: {
                **m,
                "ms": ms.get(kind),
                "ms_between_points": grid.get(kind),
                "unstable_loops": unstable.get(kind, 0),
                "unstable_loops_between_points": grid_unstable.get(kind, 0),
            }
            for kind, m in per.items()
        }
        for load, per in metrics.items()
    }


@single_blas_thread
def paper_study(cfg: PaperConfig, progress: Progress = None, should_cancel: CancelCheck = None) -> StudyResult:
    """The whole pipeline with the paper's settings at one operating point (``cfg.speed_rpm``).

    Identification and validation at ``cfg.speed_rpm`` and 5 deg, the cruise design at
    ``cfg.speed_rpm`` (its 5 deg point reuses those models); the summary says which.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    a0 = PAPER_IDENTIFICATION_THROTTLE_DEG
    _tick(progress, 0.02, f"identification at {a0:g} deg / {cfg.speed_rpm:g} rpm", should_cancel)
    models, ident, model_docs = identify_models(
        cfg, ["ss", "narx", "hw", "tf"], a0, should_cancel, _design_progress(progress, should_cancel, 0.02, 0.2)
    )
    t1, c1 = time.perf_counter(), time.process_time()
    _tick(progress, 0.2, "closed-loop validation", should_cancel)
    loop_models = {m: models[m] for m in ("ss", "narx", "hw")}
    val = validate_models(
        ValidationConfig(
            kind="validation", speed_rpm=cfg.speed_rpm, throttle_deg=a0, plant=cfg.plant, noise=cfg.noise, seed=cfg.seed
        ),
        loop_models,
        a0,
        should_cancel=should_cancel,
        progress=_design_progress(progress, should_cancel, 0.2, 0.3),
    )
    if val is None:
        raise StudyCancelled("closed-loop validation")
    t2, c2 = time.perf_counter(), time.process_time()
    design = design_cruise(
        cfg,
        seed=cfg.seed,
        identified={a0: (models["ss"], models["tf"], ident)},
        progress=_design_progress(progress, should_cancel, 0.3, 0.45),
    )
    t3, c3 = time.perf_counter(), time.process_time()
    metrics, channels = _cruise_runs(
        design,
        PAPER_CONTROLLERS,
        {"ramp_up": PAPER_RAMP_UP, "ramp_down": PAPER_RAMP_DOWN},
        30.0,
        cfg.seed,
        5.0,
        progress,
        0.45,
        0.7,
        should_cancel,
    )
    t4, c4 = time.perf_counter(), time.process_time()
    robust = robustness_study(design, seed=cfg.seed, workers=2, progress=_design_progress(progress, should_cancel, 0.7, 1.0))
    t5, c5 = time.perf_counter(), time.process_time()
    damping = [p.identification["effective_damping_nms_per_rad"] for p in design.points]
    summary = {
        "operating_point": {
            "speed_rpm": cfg.speed_rpm,
            "identification_throttle_deg": a0,
            "validation_throttle_deg": a0,
            "schedule_throttle_deg": list(cfg.schedule_throttle_deg),
            "paper_speed_rpm": PAPER_SPEED_RPM,
        },
        "identification": {
            m: {
                "fit_percent": e["fit_percent_chirp"],
                "fit_percent_steps": e["fit_percent_steps"],
                "fit_percent_estimation": e["fit_percent_estimation"],
            }
            for m, e in ident["methods"].items()
        },
        "identification_detail": ident,
        "validation": val["rmse"],
        "validation_pi": val["pi"],
        "cruise": with_controller_ms(metrics, design),
        "robustness": robust,
        "design": design.summary(),
        "paper": PAPER_FIGURES,
        "comparison_notes": comparison_notes(damping, cfg.speed_rpm, validation_pre_roll_s=PRE_ROLL_S),
        "warnings": design.warnings(PAPER_CONTROLLERS),
        "timings_s": {
            "identification": t1 - t0,
            "validation": t2 - t1,
            "cruise_design": t3 - t2,
            "cruise_runs": t4 - t3,
            "robustness": t5 - t4,
        },
        # CPU time of the process (all threads) per stage: the wall times depend on what else the machine runs.
        "cpu_s": {
            "identification": c1 - c0,
            "validation": c2 - c1,
            "cruise_design": c3 - c2,
            "cruise_runs": c4 - c3,
            "robustness": c5 - c4,
        },
        "elapsed_s": t5 - t0,
        "cpu_total_s": c5 - c0,
    }
    return summary, channels, _units_of(channels), model_docs
