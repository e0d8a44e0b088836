"""Common base of fitted models: offsets, absolute simulation, serialisation.

Every fitted model is a frozen dataclass working on deviation variables at its own sample
time ``dt_s``; the operating point (``u_offset``, ``y_offset``) is only used by
:meth:`IdentifiedModel.simulate_absolute`.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol, TypeVar

import numpy as np

from engine_core.errors import ConfigError, DataError, SignalShapeError
from engine_core.identification._data import as_channel
from engine_core.identification.metrics import FitReport

_M = TypeVar("_M", bound="IdentifiedModel")

#: Registry of model classes by method name, filled by each model module.
MODEL_CLASSES: dict[str, type[IdentifiedModel]] = {}


class Stepper(Protocol):
    """Sample-by-sample runner (deviation units, model sample time)."""

    def step(self, u_k: float) -> float:
        """Advance one sample with input ``u_k``; return the output at this sample."""
        ...


def freeze(x: Any) -> np.ndarray:
    """Read-only float copy of an array parameter."""
    arr = np.array(x, dtype=float)
    arr.setflags(write=False)
    return arr


def check_horizon(horizon: int) -> int:
    """Validate a prediction horizon (positive integer, samples)."""
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise ConfigError("horizon", f"must be a positive integer number of samples, got {horizon!r}")
    return int(horizon)


@dataclass(frozen=True, eq=False, kw_only=True)
class IdentifiedModel(ABC):
    """Base class of identified models.

    Attributes
    ----------
    dt_s : float
        Model sample time, s (the decimated one).
    options : Mapping
        Estimator options that produced the model (JSON-serialisable values).
    report : FitReport
        Diagnostics of the fit.
    u_offset, y_offset : float
        Operating point in absolute units; 0.0 unless set by :meth:`with_offsets`.
    """

    method: ClassVar[str]

    dt_s: float
    options: Mapping[str, Any] = field(default_factory=dict)
    report: FitReport = field(default_factory=FitReport)
    u_offset: float = 0.0
    y_offset: float = 0.0

    @abstractmethod
    def simulate(self, u: Any, *, y_init: float | np.ndarray | None = None) -> np.ndarray:
        """Free-run simulation on deviations, shape (n_samples,)."""

    @abstractmethod
    def predict(self, u: Any, y: Any, horizon: int) -> np.ndarray:
        """k-step-ahead prediction :math:`\\hat y(t|t-k)`, shape (n_samples,)."""

    @abstractmethod
    def make_stepper(self, y_init: float | np.ndarray | None = None) -> Stepper:
        """Stateful runner with ``.step(u_k) -> y_k`` at the model sample time."""

    @abstractmethod
    def _params_to_dict(self) -> dict[str, Any]:
        """Model-specific parameters as JSON-serialisable values."""

    @classmethod
    @abstractmethod
    def _params_from_dict(cls, d: Mapping[str, Any]) -> dict[str, Any]:
        """Constructor keyword arguments from :meth:`_params_to_dict` output."""

    def simulate_status(self, u: Any, *, y_init: float | np.ndarray | None = None) -> tuple[np.ndarray, bool]:
        """Free run plus a divergence flag (True when the output had to be bounded)."""
        return self.simulate(u, y_init=y_init), False

    def estimation_output(self, u: np.ndarray) -> tuple[np.ndarray, bool]:
        """Free run on the estimation record, with the initial condition estimated there."""
        return self.simulate_status(u)

    def with_offsets(self: _M, u0: float, y0: float) -> _M:
        """Copy with operating point ``u0`` (input units) and ``y0`` (output units)."""
        return dataclasses.replace(self, u_offset=float(u0), y_offset=float(y0))

    def simulate_absolute(self, u_abs: Any) -> np.ndarray:
        """Simulation in absolute units: ``simulate(u_abs - u_offset) + y_offset``."""
        u_arr = as_channel(u_abs, "u_abs")
        return self.simulate(u_arr - self.u_offset) + self.y_offset

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict; :func:`model_from_dict` restores an identical model."""
        return {
            "method": self.method,
            "dt_s": float(self.dt_s),
            "options": dict(self.options),
            "u_offset": float(self.u_offset),
            "y_offset": float(self.y_offset),
            "report": self.report.to_dict(),
            "params": self._params_to_dict(),
        }

    @classmethod
    def from_dict(cls: type[_M], d: Mapping[str, Any]) -> _M:
        """Rebuild a model from :meth:`to_dict` output."""
        if d.get("method") != cls.method:
            raise DataError(f"dict holds a {d.get('method')!r} model, expected {cls.method!r}")
        return cls(
            dt_s=float(d["dt_s"]),
            options=dict(d["options"]),
            report=FitReport.from_dict(d["report"]),
            u_offset=float(d["u_offset"]),
            y_offset=float(d["y_offset"]),
            **cls._params_from_dict(d["params"]),
        )


def model_from_dict(d: Mapping[str, Any]) -> IdentifiedModel:
    """Rebuild any identified model from its :meth:`IdentifiedModel.to_dict` output."""
    method = d.get("method")
    if method not in MODEL_CLASSES:
        raise DataError(f"unknown model method {method!r}; expected one of {sorted(MODEL_CLASSES)}")
    return MODEL_CLASSES[str(method)].from_dict(d)


def input_array(u: Any, name: str = "u") -> np.ndarray:
    """Checked 1-D input for simulation."""
    return as_channel(u, name)


def prediction_pair(u: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
    """Checked equal-length input/output for prediction."""
    u_arr = as_channel(u, "u")
    y_arr = as_channel(y, "y")
    if u_arr.shape != y_arr.shape:
        raise SignalShapeError(f"u and y must have the same length: u has {u_arr.shape[0]} samples, y has {y_arr.shape[0]}")
    return u_arr, y_arr
