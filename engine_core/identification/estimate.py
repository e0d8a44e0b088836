"""The one entry point :func:`identify`: checks, decimation, estimator dispatch, report."""

from __future__ import annotations

import dataclasses
import inspect
import time
from collections.abc import Callable
from typing import Any, Literal

import numpy as np

from engine_core._blas import single_blas_thread
from engine_core.errors import ConfigError, SignalShapeError
from engine_core.identification import hammerstein_wiener, n4sid, narx, tf
from engine_core.identification._data import DEFAULT_DECIMATE_TO_HZ, Record, prepare
from engine_core.identification.base import MODEL_CLASSES, IdentifiedModel
from engine_core.identification.metrics import FitReport, fit_percent, nrmse, residual_fields, rmse

Method = Literal["ss", "narx", "hw", "tf"]

_FITTERS: dict[str, Callable[..., tuple[dict[str, Any], FitReport]]] = {
    "ss": n4sid.fit_state_space,
    "narx": narx.fit_narx,
    "hw": hammerstein_wiener.fit_hammerstein_wiener,
    "tf": tf.fit_transfer_function,
}


def _options_checked(method: str, options: dict[str, Any]) -> None:
    accepted = [p for p in inspect.signature(_FITTERS[method]).parameters if p not in ("u", "y", "dt_s")]
    unknown = sorted(set(options) - set(accepted))
    if unknown:
        raise ConfigError(unknown[0], f"unknown option for method {method!r}; accepted: {accepted}")


@single_blas_thread  # thousands of small BLAS calls; a busy thread pool made a 1 M-sample dot ~1000x slower
def identify(
    method: Method,
    *,
    u: Any,
    y: Any,
    dt_s: float,
    u_val: Any = None,
    y_val: Any = None,
    decimate_to_hz: float | None = DEFAULT_DECIMATE_TO_HZ,
    **options: Any,
) -> IdentifiedModel:
    """Identify a SISO model from an input/output record.

    Parameters
    ----------
    method : {"ss", "narx", "hw", "tf"}
        ``"ss"`` N4SID state space (+ refinement, :func:`n4sid.fit_state_space`),
        ``"narx"`` nonlinear ARX (:func:`narx.fit_narx`), ``"hw"`` Hammerstein-Wiener
        (:func:`hammerstein_wiener.fit_hammerstein_wiener`), ``"tf"`` continuous minimum-phase
        transfer function (:func:`tf.fit_transfer_function`).
    u, y : array_like, shape (n_samples,) or (n_samples, 1)
        Input and output deviations from the operating point (e.g. ``throttle_deg``,
        ``torque_nm``), sampled every ``dt_s``.
    dt_s : float
        Sample time of the record, s (> 0).
    u_val, y_val : array_like, optional
        Validation record at the same sample time; both or neither.
    decimate_to_hz : float or None, default None
        Target model sample rate, Hz; None (the default) keeps the record's rate. Otherwise
        the record (and the validation record) is low-pass filtered without phase
        (Butterworth, 0.8 x new Nyquist, ``sosfiltfilt``) and decimated by
        ``floor(1 / (dt_s * decimate_to_hz))``, the model's ``dt_s`` is the decimated sample
        time and ``report.rate_change`` says so.
    **options
        Passed to the estimator (see the functions above); unknown names raise
        :class:`~engine_core.errors.ConfigError`.

    Returns
    -------
    IdentifiedModel
        Frozen fitted model whose ``report`` holds free-run fit %, NRMSE and RMSE on the
        estimation (and validation) data, one-step residual tests and diagnostics.

    Raises
    ------
    SignalShapeError
        Different lengths, wrong shapes, NaN/inf.
    DataError
        Constant input, too few samples for the orders, an order above the Hankel rank.
    ConfigError
        Non-positive ``dt_s``, unknown method or option, invalid option values.
    """
    t0 = time.perf_counter()
    if method not in _FITTERS:
        raise ConfigError("method", f"expected one of {sorted(_FITTERS)}, got {method!r}")
    _options_checked(method, options)
    rec = prepare(u, y, dt_s, decimate_to_hz)
    val: Record | None = None
    if (u_val is None) != (y_val is None):
        raise SignalShapeError("u_val and y_val must be given together (got only one)")
    if u_val is not None:
        val = prepare(u_val, y_val, dt_s, decimate_to_hz, suffix="_val")
    params, prelim = _FITTERS[method](rec.u, rec.y, rec.dt_s, **options)
    model = MODEL_CLASSES[method](
        dt_s=rec.dt_s,
        options={"decimate_to_hz": decimate_to_hz, **options},
        report=prelim,
        **params,
    )
    y_hat, diverged = model.estimation_output(rec.u)
    residual = rec.y - model.predict(rec.u, rec.y, 1)
    fields: dict[str, Any] = {
        "fit_percent": fit_percent(rec.y, y_hat),
        "nrmse": nrmse(rec.y, y_hat),
        "rmse": rmse(rec.y, y_hat),
        "n_samples": int(rec.u.shape[0]),
        **residual_fields(rec.u, residual),
    }
    warnings = list(prelim.warnings)
    if val is not None:
        y_val_hat, div_val = model.simulate_status(val.u)
        fields.update(
            fit_percent_validation=fit_percent(val.y, y_val_hat),
            nrmse_validation=nrmse(val.y, y_val_hat),
            rmse_validation=rmse(val.y, y_val_hat),
        )
        if div_val:
            warnings.append("free-run simulation diverged on the validation data (output bounded)")
        diverged = diverged or div_val
    if diverged and not prelim.diverged:
        warnings.append("free-run simulation diverged on the estimation data (output bounded)")
    if not np.isfinite(fields["fit_percent"]):
        warnings.append("fit % is not finite")
    if rec.factor > 1:
        fields["rate_change"] = (
            f"decimated by {rec.factor} from {1.0 / float(dt_s):.6g} Hz to {1.0 / rec.dt_s:.6g} Hz "
            "(zero-phase Butterworth anti-alias filter at 0.8 x the new Nyquist frequency)"
        )
    report = dataclasses.replace(
        prelim,
        **fields,
        diverged=diverged or prelim.diverged,
        warnings=tuple(dict.fromkeys(warnings)),
        elapsed_s=time.perf_counter() - t0,
    )
    return dataclasses.replace(model, report=report)
