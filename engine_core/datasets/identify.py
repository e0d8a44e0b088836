"""Identify a stored dataset: load, preprocess, select orders, fit every method, score."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from engine_core.config import DatasetIdentificationConfig
from engine_core.datasets.preprocess import Prepared, prepare_dataset
from engine_core.errors import DatasetError

#: SS orders tried when ``ss_order`` is None.
SS_ORDERS = range(1, 7)


def load_dataset_file(path: str | Path) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, str]]:
    """Time, channels and units of a dataset file written by the server (``.npz``)."""
    with np.load(path, allow_pickle=False) as npz:
        units = json.loads(str(npz["__units__"])) if "__units__" in npz.files else {}
        channels = {k: np.asarray(npz[k], dtype=np.float64) for k in npz.files if k != "__units__"}
    return channels.pop("time_s"), channels, units


def _ss_order_selection(prep: Prepared, nk: int) -> dict[str, Any]:
    from engine_core.identification import identify
    from engine_core.identification.order_selection import select_order

    def fit(n: int) -> tuple[np.ndarray, np.ndarray, int]:
        m = identify("ss", u=prep.u, y=prep.y, dt_s=prep.dt_s, decimate_to_hz=None, order=n, refine=False, nk=nk)
        residual = prep.y - m.predict(prep.u, prep.y, 1)
        return (
            residual,
            m.simulate(prep.u_val)[prep.n_warmup :],
            n * (2 + 1) + 1,
        )  # A (companion), B, C, D of a SISO n-state model

    usable = [n for n in SS_ORDERS if 4 * n + 2 < prep.u.size // 4]
    return select_order(usable, fit, prep.y_val[prep.n_warmup :]).to_dict()


def run_dataset_identification(
    config: DatasetIdentificationConfig,
    *,
    on_progress: Callable[[float, str], None] | None = None,
    should_cancel: Callable[[], bool] | None = None,
) -> dict[str, Any]:
    """Fit ``config.methods`` to the dataset in ``config.dataset_file``.

    Returns
    -------
    dict
        ``channels`` (validation range: time, input, measured output, each model's free-run
        simulation, in absolute units), ``units``, ``summary`` (preprocessing steps, per-method
        fit %, delay, order selection, Bode, empirical FRF), ``models`` (empty when cancelled)
        and ``cancelled``.
    """
    from engine_core.identification import identify
    from engine_core.identification._oe import estimate_delay
    from engine_core.identification.experiment import frequency_response
    from engine_core.identification.frf import empirical_frf
    from engine_core.identification.metrics import fit_percent
    from engine_core.identification.uncertainty import confidence, estimate_uncertainty

    def progress(f: float, msg: str) -> None:
        if on_progress is not None:
            on_progress(f, msg)

    def cancelled() -> bool:
        return should_cancel is not None and should_cancel()

    t_start = time.perf_counter()
    if config.dataset_file is None or config.mapping is None:
        raise DatasetError("mapping", "the dataset has no channel mapping: give one in the run or map the dataset's channels")
    progress(0.02, "loading the dataset")
    time_s, channels, units = load_dataset_file(config.dataset_file)
    prep = prepare_dataset(time_s, channels, config.mapping, config.preprocessing)
    progress(0.1, "preprocessed")
    y_unit = units.get(config.mapping.output or "", "Nm") if config.mapping.output_mode == "direct" else "Nm"
    u_unit = units.get(config.mapping.input, "-")
    nk = estimate_delay(prep.u, prep.y, prep.dt_s) if config.nk == "auto" else config.nk
    summary: dict[str, Any] = {
        "dataset_id": config.dataset_id,
        "preprocessing": list(prep.steps),
        "rate_change": prep.rate_change,
        "model_rate_hz": 1.0 / prep.dt_s,
        "native_rate_hz": 1.0 / prep.native_dt_s,
        "operating_point": {"u": prep.u_offset, "y": prep.y_offset, "u_unit": u_unit, "y_unit": y_unit},
        "input_delay_samples": int(nk),
        "input_delay_s": int(nk) * prep.dt_s,
        "delay_source": "estimated (nk = auto)" if config.nk == "auto" else "given",
        "empirical_frf": empirical_frf(prep.u, prep.y, prep.dt_s).to_dict(),
        "methods": {},
    }
    models: list[dict[str, Any]] = []
    w = prep.n_warmup
    t_val = prep.validation_range.start_s + np.arange(prep.u_val.size - w) * prep.dt_s
    out: dict[str, np.ndarray] = {
        "time_s": t_val,
        "input": prep.u_val[w:] + prep.u_offset,
        "measured": prep.y_val[w:] + prep.y_offset,
    }
    for j, method in enumerate(config.methods):
        if cancelled():
            return {"cancelled": True, "channels": out, "units": {}, "summary": summary, "models": []}
        progress(0.1 + 0.9 * j / len(config.methods), f"fitting {method}")
        options: dict[str, Any] = {"nk": int(nk)}
        if method == "ss":
            order = config.ss_order
            if order is None:
                selection = _ss_order_selection(prep, int(nk))
                summary["order_selection"] = {"ss": selection}
                order = int(selection["suggested_order"])
            options["order"] = order
        model = identify(
            method, u=prep.u, y=prep.y, dt_s=prep.dt_s, u_val=prep.u_val, y_val=prep.y_val, decimate_to_hz=None, **options
        ).with_offsets(prep.u_offset, prep.y_offset)
        r = model.report
        y_val_hat = model.simulate(prep.u_val)[w:]
        fit_val = fit_percent(prep.y_val[w:], y_val_hat)
        entry: dict[str, Any] = {
            "fit_percent_estimation": r.fit_percent,
            "fit_percent_validation": fit_val,
            "elapsed_s": r.elapsed_s,
            "warnings": list(r.warnings),
            "input_delay_samples": r.input_delay,
            "order": getattr(model, "order", None),
            "refinement_start": r.refinement_start,
            "bode": frequency_response(model),
        }
        unc = estimate_uncertainty(model, prep.u, prep.y)
        if unc is not None:
            entry["uncertainty"] = unc.to_dict()
            if entry["bode"] is not None:
                entry["bode_confidence"] = confidence(model, unc, np.asarray(entry["bode"]["frequency_hz"]))
        zeros, poles = getattr(model, "zeros", None), getattr(model, "poles", None)
        if zeros is not None and poles is not None:
            entry["zeros"] = [[float(np.real(z)), float(np.imag(z))] for z in zeros]
            entry["poles"] = [[float(np.real(p)), float(np.imag(p))] for p in poles]
        summary["methods"][method] = entry
        out[f"{method}_simulated"] = y_val_hat + prep.y_offset
        models.append(
            {
                "name": f"{method} of dataset {config.dataset_id[:8]}",
                "method": method,
                "model": model.to_dict(),
                "operating_point": {"u": prep.u_offset, "y": prep.y_offset},
                "source": {"kind": "dataset", "dataset_id": config.dataset_id},
                "preprocessing": {"document": config.preprocessing.model_dump(mode="json"), "steps": list(prep.steps)},
                "fit_percent_validation": fit_val,
            }
        )
    summary["elapsed_s"] = time.perf_counter() - t_start
    progress(1.0, "done")
    out_units = {"time_s": "s", "input": u_unit, "measured": y_unit, **{f"{m}_simulated": y_unit for m in config.methods}}
    return {"cancelled": False, "channels": out, "units": out_units, "summary": summary, "models": models}
