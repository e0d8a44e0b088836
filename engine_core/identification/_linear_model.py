"""Behaviour shared by models whose dynamics are a discrete SISO state-space system."""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass
from typing import Any

import control
import numpy as np

from engine_core.identification import _linear
from engine_core.identification.base import (
    IdentifiedModel,
    check_horizon,
    input_array,
    prediction_pair,
)


@dataclass(frozen=True, eq=False, kw_only=True)
class DiscreteLinearModel(IdentifiedModel):
    """A model that is (or whose dynamic block is) ``x+ = A x + B u, y = C x + D u``.

    Subclasses provide :meth:`discrete_matrices` and the observer gain :attr:`k_gain` used
    by :meth:`predict`.
    """

    @abstractmethod
    def discrete_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C, D) at the model sample time; shapes (n,n), (n,1), (1,n), (1,1)."""

    @property
    @abstractmethod
    def k_gain(self) -> np.ndarray:
        """Observer (innovation) gain, shape (n, 1), fitted on one-step prediction error."""

    def simulate(self, u: Any, *, y_init: float | np.ndarray | None = None) -> np.ndarray:
        """Free-run simulation.

        Parameters
        ----------
        u : array_like, shape (n_samples,)
            Input deviation at the model sample time.
        y_init : float or array_like, optional
            Output history before t = 0 (most recent last; a scalar means the output held at
            that value) with the input held at ``u[0]``. None starts from rest (zero state).

        Returns
        -------
        ndarray, shape (n_samples,)
            Output deviation.
        """
        u_arr = input_array(u)
        mats = self.discrete_matrices()
        return _linear.simulate(*mats, u_arr, _linear.initial_state(*mats, u_arr, y_init))

    def predict(self, u: Any, y: Any, horizon: int) -> np.ndarray:
        """k-step-ahead prediction :math:`\\hat y(t|t-k)` with the fitted observer.

        Parameters
        ----------
        u, y : array_like, shape (n_samples,)
            Measured input and output deviations.
        horizon : int
            Prediction horizon k >= 1, samples.

        Returns
        -------
        ndarray, shape (n_samples,)
        """
        u_arr, y_arr = prediction_pair(u, y)
        k = check_horizon(horizon)
        return _linear.predictor_outputs(*self.discrete_matrices(), self.k_gain, u_arr, y_arr, k)

    def make_stepper(self, y_init: float | np.ndarray | None = None) -> _linear.LinearStepper:
        """Stepper from rest, or from the output history ``y_init`` with zero input."""
        mats = self.discrete_matrices()
        x0 = _linear.initial_state(*mats, np.zeros(1), y_init)
        return _linear.LinearStepper(*mats, x0)

    @property
    def poles(self) -> np.ndarray:
        """Discrete poles (z-plane), shape (n,)."""
        return np.linalg.eigvals(self.discrete_matrices()[0])

    @property
    def zeros(self) -> np.ndarray:
        """Discrete zeros (z-plane) of the input-output transfer function."""
        num, _ = _linear.ss_to_tf(*self.discrete_matrices())
        nz = np.trim_zeros(num, "f")
        return np.roots(nz) if nz.size > 1 else np.zeros(0, dtype=complex)

    @property
    def is_minimum_phase(self) -> bool:
        """True when every zero lies strictly inside the unit circle."""
        return bool(np.all(np.abs(self.zeros) < 1.0))

    @property
    def dc_gain(self) -> float:
        """Static gain (output units per input unit)."""
        num, den = _linear.ss_to_tf(*self.discrete_matrices())
        return float(np.sum(num) / np.sum(den))

    def to_control(self) -> control.StateSpace:
        """python-control discrete state-space system with ``dt = dt_s``."""
        a_mat, b_mat, c_mat, d_mat = self.discrete_matrices()
        return control.ss(a_mat, b_mat, c_mat, d_mat, self.dt_s)
