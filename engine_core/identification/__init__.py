"""System identification of the engine torque response.

Array convention: signals are single-channel, time-major; 1-D ``(n_samples,)`` or
``(n_samples, 1)`` arrays are accepted and checked on entry. Models work on deviations
from an operating point (``u_offset``, ``y_offset``) at their own sample time ``dt_s``,
which is the record's unless a decimation is asked for (``decimate_to_hz``; the default
:data:`DEFAULT_DECIMATE_TO_HZ` = None keeps the rate, and any change is reported in
``FitReport.rate_change``).

Methods of :func:`identify`: ``"ss"`` (N4SID + simulation-error refinement, paper
Eq. 19), ``"narx"`` (nonlinear ARX, paper Eq. 20), ``"hw"`` (Hammerstein-Wiener),
``"tf"`` (continuous minimum-phase transfer function for the disturbance observer).
"""

from engine_core.identification._data import DEFAULT_DECIMATE_TO_HZ
from engine_core.identification.base import IdentifiedModel, Stepper, model_from_dict
from engine_core.identification.estimate import identify
from engine_core.identification.hammerstein_wiener import HammersteinWienerModel
from engine_core.identification.metrics import (
    FitReport,
    correlation_band,
    fit_percent,
    input_residual_crosscorrelation,
    nrmse,
    residual_autocorrelation,
    rmse,
)
from engine_core.identification.n4sid import StateSpaceModel
from engine_core.identification.narx import NarxModel
from engine_core.identification.tf import TransferFunctionModel

__all__ = [
    "DEFAULT_DECIMATE_TO_HZ",
    "FitReport",
    "HammersteinWienerModel",
    "IdentifiedModel",
    "NarxModel",
    "StateSpaceModel",
    "Stepper",
    "TransferFunctionModel",
    "correlation_band",
    "fit_percent",
    "identify",
    "input_residual_crosscorrelation",
    "model_from_dict",
    "nrmse",
    "residual_autocorrelation",
    "rmse",
]
