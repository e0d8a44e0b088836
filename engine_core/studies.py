"""The paper's studies end to end, one function per study (paper §4-7).

Each returns ``(summary, channels, units, models)``; :func:`engine_core.runs.execute`
wraps them as run outcomes for the CLI and the server.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from engine_core.config import (
    PAPER_RAMP_DOWN,
    PAPER_RAMP_UP,
    CruiseConfig,
    IdentificationConfig,
    PaperConfig,
    RunBase,
    ValidationConfig,
)
from engine_core.control.cruise import CruiseDesign, design_cruise, simulate_cruise
from engine_core.control.validation import validate_models
from engine_core.errors import ConfigError
from engine_core.identification.base import IdentifiedModel, model_from_dict
from engine_core.identification.experiment import run_identification
from engine_core.paper import PAPER_FIGURES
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
    cfg: ValidationConfig | PaperConfig, methods: list[str], throttle_deg: float, should_cancel: CancelCheck = None
) -> tuple[dict[str, IdentifiedModel], dict[str, Any], list[dict[str, Any]]]:
    """Identify ``methods`` at the operating point with the default experiment."""
    idc = IdentificationConfig(kind="identification", speed_rpm=2000.0 if isinstance(cfg, PaperConfig) else cfg.speed_rpm,
                               throttle_deg=throttle_deg, methods=methods, plant=cfg.plant, noise=cfg.noise, seed=cfg.seed)  # type: ignore[arg-type]
    res = run_identification(idc, should_cancel=should_cancel)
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


VALIDATED_METHODS = ("ss", "narx", "hw")


def with_stored_models(doc: dict[str, Any], models: list[dict[str, Any]]) -> dict[str, Any]:
    """A run document with the stored model documents ``models`` (in ``model_ids`` order) embedded.

    For a validation, ``throttle_deg`` and ``methods`` default to the models' own operating
    throttle and types; values the document gives are kept, and must agree
    (:func:`check_stored_models`).
    """
    out = {**doc, "models": models}
    if doc.get("kind") == "validation":
        try:
            ops = {round(float(m["model"]["u_offset"]), 6) for m in models}
            methods = [str(m["method"]) for m in models]
        except (KeyError, TypeError, ValueError):
            return out  # not model documents: check_stored_models names the entry
        if len(ops) == 1:
            out.setdefault("throttle_deg", ops.pop())
        if set(methods) <= set(VALIDATED_METHODS):
            out.setdefault("methods", methods)
    return out


def _stored_entries(cfg: ValidationConfig | CruiseConfig) -> list[tuple[str, str, str, IdentifiedModel, dict[str, Any]]]:
    """(field, reference, method, model, document) of each embedded model; refuses non-models."""
    if cfg.model_ids and not cfg.models:
        raise ConfigError("model_ids", "stored models are resolved by the run history; submit this run through the REST API")
    out = []
    for k, doc in enumerate(cfg.models):
        name = f"model_ids.{k}" if k < len(cfg.model_ids) else f"models.{k}"
        ref = cfg.model_ids[k] if k < len(cfg.model_ids) else f"models[{k}]"
        try:
            method, model = str(doc["method"]), model_from_dict(doc["model"])
        except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
            raise ConfigError(name, f"{ref} is not a stored model document ({type(exc).__name__}: {exc})") from exc
        speed = (doc.get("operating_point") or {}).get("speed_rpm")
        if speed is not None and abs(float(speed) - cfg.speed_rpm) > 1e-6:
            raise ConfigError(name, f"{ref} was identified at {float(speed):g} rpm; this run holds {cfg.speed_rpm:g} rpm")
        if not 1e-4 <= float(model.dt_s) <= 0.5:
            raise ConfigError(name, f"{ref} has dt_s = {model.dt_s!r} s, outside 1e-4 to 0.5 s")
        out.append((name, ref, method, model, doc))
    return out


def stored_validation_models(cfg: ValidationConfig) -> tuple[dict[str, IdentifiedModel], float]:
    """The stored models a validation config brings, by type, and their operating throttle [deg].

    One SS, NARX or HW model per type, all identified at one throttle (``throttle_deg``)
    and at the config's speed; a bad set raises :class:`ConfigError` naming the entry.
    """
    models: dict[str, IdentifiedModel] = {}
    for name, ref, method, model, _ in _stored_entries(cfg):
        if method not in VALIDATED_METHODS:
            raise ConfigError(name, f"{ref} is a {method} model; validation takes SS, NARX and HW models")
        if method in models:
            raise ConfigError(name, f"{ref} is a second {method} model: choose one model per type")
        models[method] = model
    ops = sorted({round(float(m.u_offset), 6) for m in models.values()})
    if len(ops) != 1:
        raise ConfigError("model_ids", f"the models come from different operating points ({', '.join(f'{a:g}' for a in ops)} deg); "
                                       "choose models of one operating point")
    if abs(cfg.throttle_deg - ops[0]) > 1e-6:
        raise ConfigError("throttle_deg", f"the stored models were identified at {ops[0]:g} deg, not {cfg.throttle_deg:g}; "
                                          f"leave throttle_deg out or set it to {ops[0]:g}")
    if set(cfg.methods) != set(models):
        raise ConfigError("methods", f"methods {sorted(cfg.methods)} do not match the stored models' types {sorted(models)}; "
                                     "leave methods out")
    return models, ops[0]


def check_stored_models(cfg: RunBase) -> None:
    """Raise :class:`ConfigError` if a validation or cruise config brings a wrong set of stored models."""
    if isinstance(cfg, ValidationConfig) and (cfg.models or cfg.model_ids):
        stored_validation_models(cfg)
    elif isinstance(cfg, CruiseConfig) and (cfg.models or cfg.model_ids):
        stored_scheduling_models(cfg)


def validation_study(cfg: ValidationConfig, progress: Progress = None, should_cancel: CancelCheck = None) -> StudyResult:
    """Identify SS / NARX / HW at the operating point (or take stored models), then validate each in the torque loop."""
    if cfg.models or cfg.model_ids:
        models, throttle = stored_validation_models(cfg)
        model_docs: list[dict[str, Any]] = []
        ident: dict[str, Any] = {"methods": {}, "source": "stored models"}
    else:
        _tick(progress, 0.05, "identifying models", should_cancel)
        models, ident, model_docs = identify_models(cfg, list(cfg.methods), cfg.throttle_deg, should_cancel)
        throttle = cfg.throttle_deg
    _tick(progress, 0.5, "running the torque loops", should_cancel)
    val = validate_models(cfg, models, throttle, should_cancel=should_cancel)
    if val is None:
        raise StudyCancelled("closed-loop validation")
    summary = {"rmse": val["rmse"], "pi": val["pi"], "sequences": val["sequences"], "pre_roll_s": val["pre_roll_s"],
               "identification": ident["methods"], "model_ids": list(cfg.model_ids), "operating_throttle_deg": throttle}
    channels = _overlay_channels(val["overlays"])
    units = _units_of(channels)
    return summary, channels, units, model_docs


def _cruise_runs(design: CruiseDesign, controllers: list[str], loads: dict[str, Any], duration_s: float, seed: int, band_rpm: float,
                 progress: Progress, f0: float, f1: float, should_cancel: CancelCheck = None) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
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


def stored_scheduling_models(cfg: CruiseConfig) -> dict[float, tuple[IdentifiedModel, IdentifiedModel, dict[str, Any]]]:
    """The scheduling points a cruise config brings stored models for: throttle -> (SS, TF, source).

    Each point needs one SS model (for the PID tuning) and one TF model (for the observer),
    identified at that throttle and at the config's speed.  A bad set raises
    :class:`ConfigError` naming ``model_ids.<k>``.
    """
    points = sorted({*cfg.schedule_throttle_deg, cfg.fixed_throttle_deg})
    found: dict[float, dict[str, tuple[IdentifiedModel, str]]] = {}
    for name, ref, method, model, _ in _stored_entries(cfg):
        if method not in ("ss", "tf"):
            raise ConfigError(name, f"{ref} is a {method} model; a cruise design takes SS and TF models")
        match = [a for a in points if abs(a - float(model.u_offset)) < 1e-6]
        if not match:
            raise ConfigError(name, f"{ref} was identified at {float(model.u_offset):g} deg, which is not a scheduling point "
                                    f"({', '.join(f'{a:g}' for a in points)} deg)")
        if method in found.setdefault(match[0], {}):
            raise ConfigError(name, f"{ref} is a second {method} model of the {match[0]:g} deg point")
        found[match[0]][method] = (model, ref)
    for a, ms in found.items():
        if set(ms) != {"ss", "tf"}:
            have = next(iter(ms))
            raise ConfigError("model_ids", f"the {a:g} deg point has a {have} model only: give it an SS and a TF model")
    out = {}
    for a, ms in found.items():
        methods = {}
        for method, (model, _) in ms.items():
            entry: dict[str, Any] = {"fit_percent_steps": None, "fit_percent_estimation": model.report.fit_percent}
            zeros = getattr(model, "zeros", None)
            if zeros is not None:
                entry["zeros"] = [[float(np.real(z)), float(np.imag(z))] for z in zeros]
            methods[method] = entry
        source = {"source": "stored models", "model_ids": [ms["ss"][1], ms["tf"][1]], "methods": methods}
        out[a] = (ms["ss"][0], ms["tf"][0], source)
    return out


def cruise_study(cfg: CruiseConfig, progress: Progress = None, should_cancel: CancelCheck = None) -> StudyResult:
    """Design the scheduled controllers and run each requested controller against the load.

    Scheduling points with stored models (``model_ids``) use them; the others are
    identified, and their SS and TF models are stored with the run.
    """
    stored = stored_scheduling_models(cfg)
    design = design_cruise(cfg, seed=cfg.seed, identified=stored, progress=_design_progress(progress, should_cancel, 0.02, 0.5))
    metrics, channels = _cruise_runs(design, list(cfg.controllers), {"run": cfg.load}, cfg.duration_s, cfg.seed, cfg.band_rpm,
                                     progress, 0.5, 1.0, should_cancel)
    summary = {"design": design.summary(), "metrics": metrics["run"], "speed_rpm": cfg.speed_rpm, "model_ids": list(cfg.model_ids)}
    models = [
        {"name": f"{method} @ {p.throttle_deg:g} deg / {cfg.speed_rpm:g} rpm (cruise design)", "method": method,
         "model": model.to_dict(), "operating_point": {"throttle_deg": p.throttle_deg, "speed_rpm": cfg.speed_rpm}}
        for p in design.points if p.throttle_deg not in stored
        for method, model in (("ss", p.ss_model), ("tf", p.tf_model))
    ]
    return summary, channels, _units_of(channels), models


def paper_study(cfg: PaperConfig, progress: Progress = None, should_cancel: CancelCheck = None) -> StudyResult:
    """The whole pipeline with the paper's settings; the summary is shaped as documented in the README."""
    t0 = time.perf_counter()
    _tick(progress, 0.02, "identification at 5 deg / 2000 rpm", should_cancel)
    models, ident, model_docs = identify_models(cfg, ["ss", "narx", "hw", "tf"], 5.0, should_cancel)
    t1 = time.perf_counter()
    _tick(progress, 0.2, "closed-loop validation", should_cancel)
    loop_models = {m: models[m] for m in ("ss", "narx", "hw")}
    val = validate_models(ValidationConfig(kind="validation", plant=cfg.plant, noise=cfg.noise, seed=cfg.seed), loop_models, 5.0,
                          should_cancel=should_cancel)
    if val is None:
        raise StudyCancelled("closed-loop validation")
    t2 = time.perf_counter()
    design = design_cruise(cfg, seed=cfg.seed, identified={5.0: (models["ss"], models["tf"], ident)},
                           progress=_design_progress(progress, should_cancel, 0.3, 0.5))
    t3 = time.perf_counter()
    controllers = ["fixed_pid", "gain_scheduled", "gain_scheduled_dob", "gain_scheduled_dob_measured"]
    metrics, channels = _cruise_runs(design, controllers, {"ramp_up": PAPER_RAMP_UP, "ramp_down": PAPER_RAMP_DOWN}, 30.0, cfg.seed, 5.0,
                                     progress, 0.5, 1.0, should_cancel)
    t4 = time.perf_counter()
    summary = {
        "identification": {m: {"fit_percent": e["fit_percent_chirp"], "fit_percent_steps": e["fit_percent_steps"],
                               "fit_percent_estimation": e["fit_percent_estimation"]} for m, e in ident["methods"].items()},
        "identification_detail": ident,
        "validation": val["rmse"],
        "cruise": metrics,
        "design": design.summary(),
        "paper": PAPER_FIGURES,
        "timings_s": {"identification": t1 - t0, "validation": t2 - t1, "cruise_design": t3 - t2, "cruise_runs": t4 - t3},
        "elapsed_s": t4 - t0,
    }
    return summary, channels, _units_of(channels), model_docs


def paper_table_text(summary: dict[str, Any]) -> str:
    """The paper's tables side by side with ours, as plain text."""
    p = summary["paper"]
    lines = ["Identification fit % (held-out chirp)      ours     paper"]
    for m in ("ss", "narx", "hw"):
        lines.append(f"  {m:<40s} {summary['identification'][m]['fit_percent']:7.2f}  {p['identification'][m]['fit_percent']:7.2f}")
    lines.append("Closed-loop validation RMSE [Nm]           ours     paper")
    for seq, per in summary["validation"].items():
        for m, e in per.items():
            ref = p["validation"].get(seq, {}).get(m, {}).get("rmse_nm")
            lines.append(f"  {seq + ' ' + m:<40s} {e['rmse_nm']:7.4f}  {ref if ref is not None else '—':>7}" + ("  (oscillating)" if e["oscillating"] else ""))
    lines.append("Cruise: max deviation [rpm] / RMSE [rpm]   ours            paper")
    for ramp, per in summary["cruise"].items():
        for c, e in per.items():
            ref = p["cruise"][ramp].get(c)
            ref_s = f"{ref['max_deviation_rpm']:.0f} / {ref['rmse_rpm']:.2f}" if ref else "—"
            lines.append(f"  {ramp + ' ' + c:<40s} {e['max_deviation_rpm']:6.2f} / {e['rmse_rpm']:5.2f}   {ref_s}")
    lines.append(f"elapsed: {summary['elapsed_s']:.2f} s")
    return "\n".join(lines)
