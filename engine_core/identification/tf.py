"""Continuous-time transfer-function identification with optional minimum-phase constraint.

Notes
-----
The model is

.. math::

    G(s) = \\frac{b_{m} s^{m} + \\dots + b_0}{s^{n} + a_{n-1} s^{n-1} + \\dots + a_0},

with n = ``n_poles`` and m = ``n_zeros``. It is fitted on the free-run simulation error of
its zero-order-hold discretisation at the model sample time. The denominator is
parameterised as a product of factors :math:`(s^2 + p s + q)` and :math:`(s + c)` with
:math:`p, q, c = \\omega_0 e^{\\theta}` (always stable; :math:`\\omega_0` fixes the time
scale). The numerator is free (``enforce_minimum_phase=False``) or a gain times factors
of the same positive form (Hurwitz, so minimum phase). The start is the N4SID +
refinement model of order n mapped to :math:`s = \\ln z / T`, with the numerator by
linear least squares. The Jacobian is analytic (chained through the discrete
coefficients, see :func:`_solve`); a record longer than :data:`LONG_RECORD_SAMPLES` is fitted
on an anti-aliased, decimated copy first (the continuous parameters do not depend on the
rate) and then refined at its own rate for :data:`POLISH_NFEV` evaluations.

The disturbance observer needs :math:`G^{-1}` to be stable, hence the constraint: a
non-minimum-phase estimate has its right-half-plane zeros reflected, :math:`z \\to -\\bar z`,
and is refitted under the constraint; the report says so.

A plant with dead time (the engine's induction-to-power delay) fitted without a delay
gets a right-half-plane zero that approximates :math:`e^{-s t_d}`; reflecting it costs fit.
With ``nk`` (samples, or ``"auto"``) the model is :math:`G(s) e^{-s\\,n_k T}`: the delay is
explicit (exact in the ZOH discretisation: :math:`z^{-n_k} G_{zoh}(z)`, no Pade) and the
minimum-phase rational part only has to describe the remaining lag.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import control
import numpy as np
import scipy.optimize
import scipy.signal

from engine_core.errors import ConfigError
from engine_core.identification import _data, _linear, _oe, n4sid
from engine_core.identification._data import check_min_samples
from engine_core.identification._linear_model import DiscreteLinearModel
from engine_core.identification.base import MODEL_CLASSES, freeze
from engine_core.identification.metrics import FitReport


def _zoh(num: np.ndarray, den: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """ZOH-discretised (A, B, C, D) of a proper continuous SISO transfer function.

    Leading numerator coefficients below 1e-14 (relative to ``den[0]``) are dropped first, as ``scipy.signal.normalize``
    would drop them, but without its "badly conditioned ... results may be meaningless" warning:
    they are exact zeros of a lower-order numerator, not a sign of a bad model.
    """
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    lead = 0
    while lead < len(num) - 1 and abs(num[lead] / den[0]) <= 1e-14:
        lead += 1
    a_c, b_c, c_c, d_c = scipy.signal.tf2ss(num[lead:], den)
    a_d, b_d = _linear.discretise_zoh(a_c, b_c, dt_s)
    return a_d, b_d, np.atleast_2d(c_c), np.atleast_2d(d_c)


@dataclass(frozen=True, eq=False, kw_only=True)
class TransferFunctionModel(DiscreteLinearModel):
    """Continuous SISO transfer function, simulated by its ZOH discretisation at ``dt_s``.

    Attributes
    ----------
    num, den : ndarray
        Coefficients in descending powers of s (``den`` monic); output units per input unit.
        They are the rational part G(s); :attr:`poles`, :attr:`zeros`, :attr:`dc_gain` and
        :meth:`to_control` describe it alone.
    k : ndarray, shape (n + input_delay, 1)
        Observer gain of the discretised model (delay included), used by :meth:`predict`.
    input_delay : int
        Input dead time in samples of ``dt_s`` (:attr:`delay_s` in seconds); the model is
        ``G(s) exp(-s * delay_s)``. :meth:`simulate`, :meth:`make_stepper` and
        :meth:`discrete_matrices` include it.
    """

    method = "tf"

    num: np.ndarray
    den: np.ndarray
    k: np.ndarray = field(default_factory=lambda: np.zeros((0, 1)))
    input_delay: int = 0
    _mats: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        mats = n4sid.with_input_delay(*_zoh(self.num, self.den, self.dt_s), self.input_delay)
        object.__setattr__(self, "_mats", tuple(freeze(m) for m in mats))

    @property
    def delay_s(self) -> float:
        """Input dead time, s (``input_delay * dt_s``)."""
        return float(self.input_delay * self.dt_s)

    def discrete_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B, C, D)`` of the ZOH discretisation, the input delay included."""
        return self._mats

    @property
    def k_gain(self) -> np.ndarray:
        """The innovation gain ``K`` of the delayed observer."""
        return self.k

    @property
    def poles(self) -> np.ndarray:
        """Continuous poles, rad/s, shape (n_poles,)."""
        return np.roots(self.den)

    @property
    def zeros(self) -> np.ndarray:
        """Continuous zeros, rad/s, shape (n_zeros,)."""
        nz = np.trim_zeros(self.num, "f")
        return np.roots(nz) if nz.size > 1 else np.zeros(0, dtype=complex)

    @property
    def is_minimum_phase(self) -> bool:
        """True when every zero has a negative real part."""
        return bool(np.all(np.real(self.zeros) < 0.0))

    @property
    def dc_gain(self) -> float:
        """Static gain ``num(0) / den(0)``, output units per input unit."""
        return float(self.num[-1] / self.den[-1])

    def to_control(self) -> control.TransferFunction:
        """python-control continuous transfer function of the rational part G(s).

        The dead time :attr:`delay_s` is not included (python-control has no exact delay);
        add it as needed, e.g. ``control.pade(model.delay_s, n)``.
        """
        return control.tf(self.num.tolist(), self.den.tolist())

    def _params_to_dict(self) -> dict[str, Any]:
        return {"num": self.num.tolist(), "den": self.den.tolist(), "k": self.k.tolist(), "input_delay": int(self.input_delay)}

    @classmethod
    def _params_from_dict(cls, d: Mapping[str, Any]) -> dict[str, Any]:
        return {
            "num": freeze(d["num"]),
            "den": freeze(d["den"]),
            "k": freeze(np.reshape(d["k"], (-1, 1))),
            "input_delay": int(d.get("input_delay", 0)),
        }


MODEL_CLASSES["tf"] = TransferFunctionModel


def _factor_params(roots: np.ndarray, omega0: float) -> np.ndarray:
    """Log-parameters of positive factors (quadratics first, then one real) from LHP roots."""
    roots = np.asarray(roots, dtype=complex)
    roots = np.where(np.real(roots) >= 0.0, -np.conj(roots), roots)
    roots = np.where(np.abs(np.real(roots)) < 1e-6 * omega0, roots - 1e-3 * omega0, roots)
    order = np.argsort(-np.abs(np.imag(roots)))  # complex pairs stay together at the front
    roots = roots[order]
    theta = []
    n_quad = roots.size // 2
    for j in range(n_quad):
        pair = roots[2 * j : 2 * j + 2]
        p = float(-np.real(pair[0] + pair[1]))
        q = float(np.real(pair[0] * pair[1]))
        theta += [np.log(max(p, 1e-9) / omega0), np.log(max(q, 1e-18) / omega0**2)]
    if roots.size % 2:
        theta.append(np.log(max(float(-np.real(roots[-1])), 1e-9) / omega0))
    return np.array(theta)


def _factor_poly(theta: np.ndarray, degree: int, omega0: float) -> np.ndarray:
    """Monic polynomial of ``degree`` from :func:`_factor_params` parameters."""
    poly = np.ones(1)
    for j in range(degree // 2):
        poly = np.polymul(poly, [1.0, omega0 * np.exp(theta[2 * j]), omega0**2 * np.exp(theta[2 * j + 1])])
    if degree % 2:
        poly = np.polymul(poly, [1.0, omega0 * np.exp(theta[degree - 1])])
    return poly


def _continuous_poles(z_poles: np.ndarray, dt_s: float) -> np.ndarray:
    """``ln z / T`` with negative or tiny real discrete poles mapped to fast real poles."""
    z_poles = np.asarray(z_poles, dtype=complex)
    bad = (np.abs(np.imag(z_poles)) < 1e-9) & (np.real(z_poles) < 1e-3)
    safe = np.where(bad, 1e-3, z_poles)
    s = np.log(safe) / dt_s
    return np.where(np.real(s) >= 0.0, -np.abs(s) - 1.0 / (100.0 * dt_s), s)


@dataclass(frozen=True)
class _Param:
    """A parameterisation: theta -> (num, den)."""

    n_poles: int
    n_zeros: int
    omega0: float
    constrained: bool

    def split(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        den = _factor_poly(theta[: self.n_poles], self.n_poles, self.omega0)
        rest = theta[self.n_poles :]
        if self.constrained:
            num = rest[0] * _factor_poly(rest[1:], self.n_zeros, self.omega0)
        else:
            scales = self.omega0 ** -np.arange(self.n_zeros, -1, -1.0)
            num = rest * scales
        return num, den


def _numerator_ls(u: np.ndarray, y: np.ndarray, den: np.ndarray, n_zeros: int, omega0: float, dt_s: float) -> np.ndarray:
    """Normalised numerator coefficients for fixed ``den`` by linear least squares."""
    cols = []
    for k in range(n_zeros, -1, -1):
        basis = np.zeros(n_zeros + 1)
        basis[n_zeros - k] = omega0 ** (-k)
        cols.append(_linear.simulate(*_zoh(basis, den, dt_s), u))
    theta = np.linalg.lstsq(np.column_stack(cols), y, rcond=None)[0]
    return np.asarray(theta)


def _discrete_coefficients(param: _Param, theta: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(b, f) of the ZOH discretisation at ``theta`` (lfilter order, f monic); None when not finite."""
    # Exponentiated factors can overflow on wild trial steps: those get a flat penalty.
    with np.errstate(over="ignore", invalid="ignore"):
        num, den = param.split(theta)
        if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))) or abs(den[-1]) > 1e200:
            return None
        mats = _zoh(num, den, dt_s)
    if not all(np.all(np.isfinite(m)) for m in mats):
        return None
    return _linear.ss_to_tf(*mats)


#: Relative step of the coefficient map's forward differences: sqrt(machine epsilon).
_MAP_STEP = float(np.sqrt(np.finfo(float).eps))


def _solve(
    param: _Param, theta0: np.ndarray, u: np.ndarray, y: np.ndarray, dt_s: float, max_nfev: int
) -> scipy.optimize.OptimizeResult:
    """Simulation-error least squares over the continuous parameters (MINPACK ``lmder``).

    The Jacobian is the chain :math:`\\partial \\hat y/\\partial\\theta =
    (\\partial \\hat y/\\partial(b, f))\\,(\\partial(b, f)/\\partial\\theta)`: the first factor
    is the output-error Jacobian of the discrete coefficients, :math:`q^{-k} u / F` and
    :math:`-q^{-k} \\hat y / F` (two ``lfilter`` passes), the second a (2n+1)-by-p matrix by
    forward differences of the coefficient map alone, which touches no data.  A Jacobian
    thus costs two filter passes where forward differences on the simulation cost p; the
    optimiser (``method="lm"``, ``x_scale="jac"``) and its budget are those of the
    finite-difference fit, so it follows the same path.
    """
    scale = float(np.std(y)) or 1.0
    n_samples = y.shape[0]

    def resid(theta: np.ndarray) -> np.ndarray:
        coeffs = _discrete_coefficients(param, theta, dt_s)
        if coeffs is None:
            return np.full(n_samples, 1e3)
        with np.errstate(over="ignore", invalid="ignore"):  # a wild trial step may overflow: penalised below
            r = (np.asarray(scipy.signal.lfilter(coeffs[0], coeffs[1], u)) - y) / scale
        return r if bool(np.all(np.isfinite(r))) else np.full(n_samples, 1e3)

    def flat(theta: np.ndarray) -> np.ndarray | None:
        coeffs = _discrete_coefficients(param, theta, dt_s)
        return None if coeffs is None else np.concatenate([coeffs[1][1:], coeffs[0]])

    def jac(theta: np.ndarray) -> np.ndarray:
        coeffs = _discrete_coefficients(param, theta, dt_s)
        if coeffs is None:
            return np.zeros((n_samples, theta.size))
        b_d, f_d = coeffs
        n = f_d.size - 1
        base = np.concatenate([f_d[1:], b_d])
        d_map = np.zeros((n + b_d.size, theta.size))
        for i in range(theta.size):  # forward differences, as scipy's "2-point" (one map per column)
            h = _MAP_STEP * max(1.0, abs(float(theta[i])))
            step = np.zeros(theta.size)
            step[i] = h
            hi = flat(theta + step)
            if hi is not None:
                d_map[:, i] = (hi - base) / h
        y_f = np.asarray(scipy.signal.lfilter([1.0], f_d, scipy.signal.lfilter(b_d, f_d, u)))
        u_f = np.asarray(scipy.signal.lfilter([1.0], f_d, u))
        cols = np.zeros((n_samples, n + b_d.size), order="F")
        for k in range(1, n + 1):  # d y_hat / d f_k = -q^-k y_hat / F
            cols[k:, k - 1] = -y_f[: n_samples - k]
        for k in range(b_d.size):  # d y_hat / d b_k = q^-k u / F
            cols[k:, n + k] = u_f[: n_samples - k]
        return np.asarray(cols @ (d_map / scale))

    return scipy.optimize.least_squares(resid, theta0, jac=jac, method="lm", max_nfev=max_nfev, x_scale="jac")


#: Records longer than this are fitted on a copy decimated to at most
#: :data:`WARM_START_SAMPLES` first (the continuous parameters do not depend on the rate),
#: then refined at the full rate for :data:`POLISH_NFEV` evaluations: MINPACK QR-factorises
#: the N-by-p Jacobian at every step, ~90 ms per step at 1 M samples, so 200 full-rate steps
#: alone took 20 s.
LONG_RECORD_SAMPLES = 200_000
#: Length of the decimated copy of a long record (at most 20 times slower than the record).
WARM_START_SAMPLES = 50_000
#: Full-rate evaluation budget after the decimated fit of a long record.
POLISH_NFEV = 20


def _fit_rational(
    u: np.ndarray, y: np.ndarray, dt_s: float, n_poles: int, n_zeros: int, enforce_minimum_phase: bool, max_nfev: int
) -> tuple[_Param, scipy.optimize.OptimizeResult, list[str]]:
    """N4SID start, free fit, and the minimum-phase refit: (parameterisation used, solution, warnings)."""
    ss_params, _ = n4sid.fit_state_space(u, y, dt_s, order=n_poles, horizon=max(10, 2 * n_poles))
    s_poles = _continuous_poles(np.linalg.eigvals(ss_params["a"]), dt_s)
    omega0 = float(np.exp(np.mean(np.log(np.abs(s_poles)))))
    scale = float(np.std(y)) or 1.0
    warnings: list[str] = []

    def solve(param: _Param, theta0: np.ndarray) -> scipy.optimize.OptimizeResult:
        return _solve(param, theta0, u, y, dt_s, max_nfev)

    free = _Param(n_poles, n_zeros, omega0, constrained=False)
    theta_den = _factor_params(s_poles, omega0)
    den0 = _factor_poly(theta_den, n_poles, omega0)
    theta0 = np.concatenate([theta_den, _numerator_ls(u, y, den0, n_zeros, omega0, dt_s)])
    sol = solve(free, theta0)
    used = free
    num, den = free.split(sol.x)
    zeros = np.roots(np.trim_zeros(num, "f")) if n_zeros else np.zeros(0)
    rhp = zeros[np.real(zeros) >= 0.0]
    if rhp.size:
        warnings.append(
            f"identified dynamics are non-minimum phase: zero(s) {np.round(rhp, 4).tolist()} rad/s in the right half plane"
        )
        if enforce_minimum_phase:
            constrained = _Param(n_poles, n_zeros, omega0, constrained=True)
            theta_z = _factor_params(zeros, omega0)
            # Gain for the reflected zeros by linear least squares (the response is linear in it).
            unit = _linear.simulate(*_zoh(_factor_poly(theta_z, n_zeros, omega0), den, dt_s), u)
            gain = float(np.dot(unit, y) / max(float(np.dot(unit, unit)), 1e-300))
            theta_c = np.concatenate([sol.x[:n_poles], [gain], theta_z])
            sol_c = solve(constrained, theta_c)
            start_cost = float(np.sum((gain * unit - y) ** 2)) / scale**2
            sol = (
                sol_c
                if 2.0 * float(sol_c.cost) <= start_cost
                else sol_c.__class__(x=theta_c, status=0, message="refit worse than reflected start")
            )
            used = constrained
    return used, sol, warnings


def fit_transfer_function(
    u: np.ndarray,
    y: np.ndarray,
    dt_s: float,
    *,
    n_poles: int = 3,
    n_zeros: int = 1,
    enforce_minimum_phase: bool = True,
    max_nfev: int = 200,
    nk: int | str = 0,
) -> tuple[dict[str, Any], FitReport]:
    """Continuous transfer function by simulation-error least squares.

    Parameters
    ----------
    u, y : ndarray, shape (n_samples,)
        Input and output deviations at sample time ``dt_s``.
    dt_s : float
        Sample time, s.
    n_poles, n_zeros : int
        Number of poles and zeros, ``0 <= n_zeros < n_poles`` (strictly proper).
    enforce_minimum_phase : bool
        Reflect right-half-plane zeros and refit with zeros constrained to the left half
        plane (True, default); with False the model is only checked and flagged.
    max_nfev : int
        Iteration budget of each nonlinear least-squares run.
    nk : int or "auto"
        Input dead time in samples (0 default: no delay). ``"auto"`` picks it by
        :func:`~engine_core.identification._oe.estimate_delay` (best free-run fit of a
        2nd-order output-error model over 0..0.1 s); the bench experiment uses it.

    Returns
    -------
    params : dict
        Keyword arguments of :class:`TransferFunctionModel` (num, den, k, input_delay).
    report : FitReport
        Preliminary report with warnings about non-minimum-phase zeros.
    """
    if isinstance(n_poles, bool) or int(n_poles) != n_poles or n_poles < 1:
        raise ConfigError("n_poles", f"must be a positive integer, got {n_poles!r}")
    if isinstance(n_zeros, bool) or int(n_zeros) != n_zeros or not 0 <= n_zeros < n_poles:
        raise ConfigError("n_zeros", f"must be an integer in [0, n_poles - 1] = [0, {n_poles - 1}], got {n_zeros!r}")
    check_min_samples(u.shape[0], 10 * (n_poles + n_zeros + 1), f"{n_poles} poles and {n_zeros} zeros")
    delay = _oe.check_delay(nk)
    if delay is None:
        delay = _oe.estimate_delay(u, y, dt_s)
    u_full = u
    u = _oe.shift(u, delay)
    if u.shape[0] > LONG_RECORD_SAMPLES:
        factor = min(-(-u.shape[0] // WARM_START_SAMPLES), 20)
        param, sol, warnings = _fit_rational(
            _data.decimate(u, factor), _data.decimate(y, factor), dt_s * factor, n_poles, n_zeros, enforce_minimum_phase, max_nfev
        )
        polish = _solve(param, np.asarray(sol.x), u, y, dt_s, POLISH_NFEV)  # lmder only accepts lower costs
        sol = polish if sol.status > 0 or polish.status > 0 else sol.__class__(x=polish.x, status=0, message=sol.message)
    else:
        param, sol, warnings = _fit_rational(u, y, dt_s, n_poles, n_zeros, enforce_minimum_phase, max_nfev)
    num, den = param.split(sol.x)
    if param.constrained:
        warnings.append(
            "enforce_minimum_phase: right-half-plane zero(s) reflected to the left half plane "
            f"and the model refitted; zeros now {np.round(np.roots(np.trim_zeros(num, 'f')), 4).tolist()} rad/s"
        )
    converged = bool(sol.status > 0)
    if not converged:
        warnings.append(f"transfer-function fit did not converge: {sol.message}")
    k_gain = _linear.fit_delayed_observer_gain(*_zoh(num, den, dt_s), delay, u_full, y)
    params = {"num": freeze(num), "den": freeze(den), "k": freeze(k_gain), "input_delay": delay}
    return params, FitReport(converged=converged, warnings=tuple(warnings), order=n_poles, input_delay=delay)
