"""Stored models brought to a run: embedding them in its document and checking the set.

A validation takes one SS, NARX or HW model per type at one operating point; a cruise design
one SS and one TF model per scheduling point.  A wrong set is a :class:`ConfigError` naming
the entry, raised when the run is posted.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from engine_core.config import CruiseConfig, EngineControlConfig, LiveConfig, RunBase, ValidationConfig
from engine_core.control.model_gate import require_design_quality
from engine_core.errors import ConfigError
from engine_core.identification.base import IdentifiedModel, model_from_dict

#: The model types a closed-loop validation takes.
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


def _stored_entries(
    cfg: ValidationConfig | CruiseConfig | EngineControlConfig,
) -> list[tuple[str, str, str, IdentifiedModel, dict[str, Any]]]:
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
        raise ConfigError(
            "model_ids",
            f"the models come from different operating points ({', '.join(f'{a:g}' for a in ops)} deg); "
            "choose models of one operating point",
        )
    if abs(cfg.throttle_deg - ops[0]) > 1e-6:
        raise ConfigError(
            "throttle_deg",
            f"the stored models were identified at {ops[0]:g} deg, not {cfg.throttle_deg:g}; "
            f"leave throttle_deg out or set it to {ops[0]:g}",
        )
    if set(cfg.methods) != set(models):
        raise ConfigError(
            "methods", f"methods {sorted(cfg.methods)} do not match the stored models' types {sorted(models)}; leave methods out"
        )
    if cfg.kp_deg_per_nm is None and "ss" not in models:
        raise ConfigError(
            "kp_deg_per_nm",
            "the torque PI is tuned on the SS model: include a stored SS model, or give kp_deg_per_nm and ki_deg_per_nm_s",
        )
    return models, ops[0]


def check_stored_models(cfg: RunBase) -> None:
    """Raise :class:`ConfigError` if a config brings a wrong set of stored models.

    Checked: a validation or cruise config, and a live session's engine control.
    """
    if isinstance(cfg, ValidationConfig) and (cfg.models or cfg.model_ids):
        stored_validation_models(cfg)
    elif isinstance(cfg, CruiseConfig) and (cfg.models or cfg.model_ids):
        stored_scheduling_models(cfg)
    elif (
        isinstance(cfg, LiveConfig)
        and cfg.engine_control is not None
        and (cfg.engine_control.models or cfg.engine_control.model_ids)
    ):
        try:
            stored_scheduling_models(cfg.engine_control)
        except ConfigError as exc:
            raise type(exc)(f"engine_control.{exc.field}", exc.message) from exc


def stored_scheduling_models(
    cfg: CruiseConfig | EngineControlConfig,
) -> dict[float, tuple[IdentifiedModel, IdentifiedModel, dict[str, Any]]]:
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
            raise ConfigError(
                name,
                f"{ref} was identified at {float(model.u_offset):g} deg, which is not a scheduling point "
                f"({', '.join(f'{a:g}' for a in points)} deg)",
            )
        if method in found.setdefault(match[0], {}):
            raise ConfigError(name, f"{ref} is a second {method} model of the {match[0]:g} deg point")
        # The quality gate, as far as it needs no tuned PID (the observer's simplified TF is
        # checked when the design runs): a bad model is refused when the run is posted.
        require_design_quality(
            model,
            method=method,
            point_deg=match[0],
            speed_rpm=cfg.speed_rpm,
            ms_max=cfg.ms_max,
            field=name,
            source=f"stored model {ref}",
            check_boundary=method == "ss",
        )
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
