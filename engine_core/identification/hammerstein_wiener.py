"""Hammerstein-Wiener identification: piecewise-linear input and output maps around OE.

Notes
-----
Model (paper Section 4.3):

.. math::

    s(t) = f(u(t)), \\qquad w(t) = \\frac{B(q)}{F(q)} s(t), \\qquad \\hat y(t) = g(w(t)),

with :math:`B(q) = q^{-n_k}(b_0 + \\dots + b_{n_b-1} q^{-n_b+1})` (``nb`` coefficients, ``nb - 1`` zeros: MATLAB's ``nlhw`` orders),
:math:`F(q) = 1 + f_1 q^{-1} + \\dots + f_{n_f} q^{-n_f}` and f, g piecewise linear through
fixed breakpoints (uniform over the input range and over the initial range of w) with free
values, extrapolated linearly. The gain ambiguity between f and B/F is removed by fixing
the static gain of the linear block to one, :math:`B(1) = F(1)` (the last B coefficient is eliminated).
All parameters are fitted by Levenberg-Marquardt on the simulation error with the exact
Jacobian,

.. math::

    \\frac{\\partial \\hat y}{\\partial v^f_i} = g'(w)\\,\\frac{B}{F}\\varphi_i(u), \\quad
    \\frac{\\partial \\hat y}{\\partial f_k} = g'(w)\\Big(-q^{-k}\\frac{w}{F}
        + q^{-n_k-n_b+1}\\frac{s}{F}\\Big), \\quad
    \\frac{\\partial \\hat y}{\\partial v^g_j} = \\varphi_j(w),

where :math:`\\varphi` are the hat functions of the breakpoints. The start is a linear
output-error model (ARX then OE refinement) with identity maps.
The model has no noise model (output error), so its k-step prediction is its simulation.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import control
import numpy as np
import scipy.signal

from engine_core.errors import ConfigError
from engine_core.identification import _linear, _oe
from engine_core.identification._data import check_min_samples
from engine_core.identification._lm import levenberg_marquardt
from engine_core.identification.base import (
    MODEL_CLASSES,
    IdentifiedModel,
    check_horizon,
    freeze,
    input_array,
    prediction_pair,
)
from engine_core.identification.metrics import FitReport


def pwl(x_bp: np.ndarray, v_bp: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Piecewise-linear map with linear extrapolation.

    Returns ``(value, slope, index, frac)``: the value at ``x``, its derivative, the left
    breakpoint index and the position within the segment (outside [0, 1] when
    extrapolating), so that ``value = (1 - frac) v[index] + frac v[index + 1]``.
    """
    idx = np.clip(np.searchsorted(x_bp, x, side="right") - 1, 0, x_bp.size - 2)
    widths = np.diff(x_bp)
    offset = x - x_bp[idx]
    slope = (np.diff(v_bp) / widths)[idx]
    return v_bp[idx] + slope * offset, slope, idx, offset / widths[idx]


@dataclass(frozen=True, eq=False, kw_only=True)
class HammersteinWienerModel(IdentifiedModel):
    """Hammerstein-Wiener model ``y = g(B/F f(u))``.

    Attributes
    ----------
    x_in, v_in : ndarray, shape (n_in,)
        Input-map breakpoints (input units) and values.
    b, f : ndarray
        Linear block in powers of :math:`q^{-1}` (lfilter order), ``f`` monic, unit DC gain.
    x_out, v_out : ndarray, shape (n_out,)
        Output-map breakpoints (linear-block output) and values (output units).
    """

    method = "hw"

    x_in: np.ndarray
    v_in: np.ndarray
    b: np.ndarray
    f: np.ndarray
    x_out: np.ndarray
    v_out: np.ndarray

    def input_map(self, u: np.ndarray) -> np.ndarray:
        """Input nonlinearity f(u)."""
        return pwl(self.x_in, self.v_in, np.asarray(u, dtype=float))[0]

    def output_map(self, w: np.ndarray) -> np.ndarray:
        """Output nonlinearity g(w)."""
        return pwl(self.x_out, self.v_out, np.asarray(w, dtype=float))[0]

    def _block(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return _linear.tf_to_observer_ss(self.b, self.f)

    def _initial_block_state(self, u0: float, y_init: float | np.ndarray | None) -> np.ndarray | None:
        if y_init is None:
            return None
        y_past = np.atleast_1d(np.asarray(y_init, dtype=float))
        # g is inverted on its (assumed monotonic) breakpoint table.
        order = np.argsort(self.v_out)
        w_past = np.interp(y_past, self.v_out[order], self.x_out[order])
        return _linear.initial_state(*self._block(), np.array([float(self.input_map(np.array([u0]))[0])]), w_past)

    def simulate(self, u: Any, *, y_init: float | np.ndarray | None = None) -> np.ndarray:
        """Free-run simulation.

        Parameters
        ----------
        u : array_like, shape (n_samples,)
            Input deviation at the model sample time.
        y_init : float or array_like, optional
            Past outputs (most recent last) with the input held at ``u[0]``; None = rest.

        Returns
        -------
        ndarray, shape (n_samples,)
        """
        u_arr = input_array(u)
        s = self.input_map(u_arr)
        if y_init is None:  # from rest: the delay as a shift, not as zero taps (3x cheaper)
            return self.output_map(_oe.delayed_lfilter(self.b, self.f, s))
        x0 = self._initial_block_state(float(u_arr[0]), y_init)
        return self.output_map(_linear.simulate(*self._block(), s, x0))

    def predict(self, u: Any, y: Any, horizon: int) -> np.ndarray:
        """k-step prediction; equal to :meth:`simulate` (output-error model, no noise model)."""
        u_arr, _ = prediction_pair(u, y)
        check_horizon(horizon)
        return self.simulate(u_arr)

    def make_stepper(self, y_init: float | np.ndarray | None = None) -> HammersteinWienerStepper:
        """Stepper from rest (or output history ``y_init`` with zero input)."""
        return HammersteinWienerStepper(self, self._initial_block_state(0.0, y_init))

    @property
    def poles(self) -> np.ndarray:
        """Poles of the linear block (z-plane)."""
        return np.roots(self.f) if self.f.size > 1 else np.zeros(0, dtype=complex)

    @property
    def zeros(self) -> np.ndarray:
        """Zeros of the linear block (z-plane), delay zeros at the origin excluded."""
        nz = np.trim_zeros(np.trim_zeros(self.b, "f"), "b")
        return np.roots(nz) if nz.size > 1 else np.zeros(0, dtype=complex)

    @property
    def is_minimum_phase(self) -> bool:
        """True when every zero of the linear block lies inside the unit circle."""
        return bool(np.all(np.abs(self.zeros) < 1.0))

    def to_control(self) -> control.StateSpace:
        """Linear block as a python-control discrete system (unit DC gain)."""
        return control.ss(*self._block(), self.dt_s)

    def _params_to_dict(self) -> dict[str, Any]:
        return {name: getattr(self, name).tolist() for name in ("x_in", "v_in", "b", "f", "x_out", "v_out")}

    @classmethod
    def _params_from_dict(cls, d: Mapping[str, Any]) -> dict[str, Any]:
        return {name: freeze(d[name]) for name in ("x_in", "v_in", "b", "f", "x_out", "v_out")}


MODEL_CLASSES["hw"] = HammersteinWienerModel


class HammersteinWienerStepper:
    """Sample-by-sample runner of a Hammerstein-Wiener model."""

    def __init__(self, model: HammersteinWienerModel, x0: np.ndarray | None) -> None:
        self._model = model
        self._lin = _linear.LinearStepper(*model._block(), x0)

    def step(self, u_k: float) -> float:
        """Advance one sample with input ``u_k``; return the output at this sample."""
        s_k = float(self._model.input_map(np.array([u_k]))[0])
        return float(self._model.output_map(np.array([self._lin.step(s_k)]))[0])


def _check_int(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or int(value) != value or value < low:
        raise ConfigError(name, f"must be an integer >= {low}, got {value!r}")
    return int(value)


def fit_hammerstein_wiener(
    u: np.ndarray,
    y: np.ndarray,
    dt_s: float,
    *,
    nb: int = 3,
    nf: int = 2,
    nk: int | str = 1,
    n_breakpoints_in: int = 10,
    n_breakpoints_out: int = 10,
    max_nfev: int = 100,
) -> tuple[dict[str, Any], FitReport]:
    """Hammerstein-Wiener fit by nonlinear least squares on the simulation error.

    Parameters
    ----------
    u, y : ndarray, shape (n_samples,)
        Input and output deviations at sample time ``dt_s``.
    dt_s : float
        Sample time, s.
    nb, nf, nk : int
        Orders of the linear block in MATLAB's ``nlhw`` convention: ``nb`` B coefficients
        (``nb - 1`` zeros; the paper's model is ``nb = 3``), ``nf`` poles, ``nk`` input delay
        (samples).
        ``nk="auto"`` picks the delay by
        :func:`~engine_core.identification._oe.estimate_delay` (best free-run fit of a
        2nd-order output-error model over 0..0.1 s); the bench experiment uses it.
    n_breakpoints_in, n_breakpoints_out : int
        Breakpoints of the input and output piecewise-linear maps (>= 2).
    max_nfev : int
        Iteration budget of the nonlinear least squares.

    Returns
    -------
    params : dict
        Keyword arguments of :class:`HammersteinWienerModel`.
    report : FitReport
    """
    nz = _check_int("nb", nb, 1) - 1  # zeros of B
    nf = _check_int("nf", nf, 1)
    nk = _oe.estimate_delay(u, y, dt_s) if nk == "auto" else _check_int("nk", nk, 0)
    n_in = _check_int("n_breakpoints_in", n_breakpoints_in, 2)
    n_out = _check_int("n_breakpoints_out", n_breakpoints_out, 2)
    n_par = n_in + n_out + nz + nf
    check_min_samples(u.shape[0], 10 * n_par + nk + nz + nf, f"Hammerstein-Wiener with {n_par} parameters")
    warnings: list[str] = []

    b0, f0 = _oe.arx_fit(u, y, nf, nz + 1, nk)
    f0 = _oe.stabilised(f0)
    b0 = _oe.numerator_fit(u, y, f0, nz + 1, nk)
    lin = _oe.refine_oe(u, y, b0, f0, delay=nk, fit_seed=False, max_nfev=50)
    gain = float(np.sum(lin.b) / np.sum(lin.f))
    if abs(gain) < 1e-12:
        gain = 1.0
        warnings.append("linear start has zero static gain; the gain normalisation may be poor")
    b_start = lin.b / gain
    x_in = np.linspace(float(np.min(u)), float(np.max(u)), n_in)
    w0 = _oe.oe_output(b_start, lin.f, gain * u, np.zeros(0))
    pad = 0.02 * (float(np.ptp(w0)) or 1.0)
    x_out = np.linspace(float(np.min(w0)) - pad, float(np.max(w0)) + pad, n_out)
    scale = float(np.std(y)) or 1.0
    n_samples = u.shape[0]
    last = nk + nz  # index of the eliminated B coefficient

    def unpack(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        v_in = theta[:n_in]
        f = np.concatenate([[1.0], theta[n_in : n_in + nf]])
        b_free = theta[n_in + nf : n_in + nf + nz]
        b = np.zeros(last + 1)
        b[nk:last] = b_free
        b[last] = np.sum(f) - np.sum(b_free)
        return v_in, b, f, theta[n_in + nf + nz :]

    # The input map's breakpoints are fixed, so the segment of every input sample is found
    # once, not at every step.
    _, _, idx_in, frac_in = pwl(x_in, np.zeros(n_in), u)
    n_par = n_in + nf + nz + n_out
    rows = np.empty((n_par, n_samples))  # the Jacobian transposed, one buffer for every step

    last_forward: dict[bytes, tuple[np.ndarray, ...]] = {}

    def forward(theta: np.ndarray) -> tuple[np.ndarray, ...]:
        # The normal equations are asked for at the step just accepted: its simulation is reused.
        key = theta.tobytes()
        if key in last_forward:
            return last_forward[key]
        v_in, b, f, v_out = unpack(theta)
        s = v_in[idx_in] + frac_in * (v_in[idx_in + 1] - v_in[idx_in])
        w = _oe.delayed_lfilter(b, f, s)
        y_hat, slope, idx_out, frac_out = pwl(x_out, v_out, w)
        last_forward.clear()
        last_forward[key] = (b, f, s, w, y_hat, slope, idx_out, frac_out)
        return last_forward[key]

    def resid(theta: np.ndarray) -> np.ndarray:
        f = np.concatenate([[1.0], theta[n_in : n_in + nf]])
        if not _oe.stable(f):
            return np.full(n_samples, 1e3)
        return (forward(theta)[4] - y) / scale

    def normal(theta: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        b, f, s, w, _, slope, idx_out, frac_out = forward(theta)
        if not _oe.stable(f):
            return np.zeros((n_par, n_par)), np.zeros(n_par)
        slope = slope / scale
        for i in range(n_in):  # the hat function of breakpoint i, filtered by B/F: one row at a time
            phi = (idx_in == i) * (1.0 - frac_in)
            phi += (idx_in == i - 1) * frac_in
            rows[i] = _oe.delayed_lfilter(b, f, phi)
            rows[i] *= slope
        s_f = scipy.signal.lfilter([1.0], f, s)
        w_f = scipy.signal.lfilter([1.0], f, w)
        for k in range(1, nf + 1):
            row = rows[n_in + k - 1]
            row[:] = 0.0
            row[last:] = s_f[: n_samples - last]
            row[k:] -= w_f[: n_samples - k]
            row *= slope
        for j in range(nz):
            row = rows[n_in + nf + j]
            row[:] = 0.0
            row[nk + j :] = s_f[: n_samples - nk - j]
            row[last:] -= s_f[: n_samples - last]
            row *= slope
        out = rows[n_in + nf + nz :]
        out[:] = 0.0
        cols = np.arange(n_samples)
        out[idx_out, cols] = (1.0 - frac_out) / scale
        out[idx_out + 1, cols] += frac_out / scale
        return rows @ rows.T, rows @ r

    theta0 = np.concatenate([gain * x_in, lin.f[1:], b_start[nk:last], x_out])
    sol = levenberg_marquardt(resid, normal, theta0, max_nfev=max_nfev)
    theta = sol.x
    converged = sol.converged
    if not converged:
        warnings.append(f"Hammerstein-Wiener fit did not converge: {sol.message}")
    v_in, b, f, v_out = unpack(theta)
    if np.any(np.diff(v_out) * np.sign(v_out[-1] - v_out[0]) < 0):
        warnings.append("output nonlinearity is not monotonic; y_init inversion is approximate")
    params = {
        "x_in": freeze(x_in),
        "v_in": freeze(v_in),
        "b": freeze(b),
        "f": freeze(f),
        "x_out": freeze(x_out),
        "v_out": freeze(v_out),
    }
    return params, FitReport(converged=converged, warnings=tuple(warnings), order=nf, input_delay=nk)
