"""Parameter covariance of the linear models and what follows from it.

Notes
-----
For an output-error fit :math:`\\hat\\theta = \\arg\\min \\sum_t (y_t - \\hat y_t(\\theta))^2`
with white output noise of variance :math:`\\sigma^2`, the asymptotic covariance is

.. math::

    \\operatorname{cov}\\hat\\theta \\approx \\hat\\sigma^2 (J^\\top J)^{-1},
    \\qquad J_{tk} = \\partial \\hat y_t / \\partial \\theta_k,
    \\qquad \\hat\\sigma^2 = \\tfrac{1}{N - d} \\textstyle\\sum_t e_t^2

(Ljung, *System Identification*, 2nd ed., Eq. 9.17), which is what MATLAB reports for
``oe``/``tfest`` models.  The parameters are the coefficients of the model as a rational
transfer function: the discrete ``B(q)/F(q)`` of an SS model (its delay-free part, the
delay fixed), the continuous ``num(s)/den(s)`` of a TF model (``den`` monic), and the
linear block of an HW model with its static maps held fixed (a conditional covariance).
``J`` is computed by central differences of the free-run simulation on the estimation
record.  Bode confidence bands and pole regions are the 2.5-97.5 % spread of the
responses and poles of :data:`N_DRAWS` parameter draws from
:math:`\\mathcal N(\\hat\\theta, \\operatorname{cov}\\hat\\theta)`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.signal

from engine_core.identification import _linear
from engine_core.identification.base import IdentifiedModel

#: Parameter draws behind the confidence bands and pole regions.
N_DRAWS = 200
#: Confidence level of the bands.
LEVEL = 0.95


@dataclass(frozen=True)
class Uncertainty:
    """Covariance of a linear model's transfer-function coefficients and its consequences.

    Attributes
    ----------
    names : tuple of str
        One name per parameter (``b0``, ``f1``, ``num0``, ``den1``, ...).
    values, std : tuple of float
        Estimates and one standard deviation of each.
    covariance : tuple of tuple of float
        The full covariance matrix, same order.
    noise_std : float
        Estimated output noise standard deviation, output units.
    """

    names: tuple[str, ...]
    values: tuple[float, ...]
    std: tuple[float, ...]
    covariance: tuple[tuple[float, ...], ...]
    noise_std: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: each coefficient with its standard deviation, and the covariance."""
        return {
            "parameters": [{"name": n, "value": v, "std": s} for n, v, s in zip(self.names, self.values, self.std, strict=True)],
            "covariance": [list(r) for r in self.covariance],
            "noise_std": self.noise_std,
        }


@dataclass(frozen=True)
class _Param:
    theta: np.ndarray
    names: tuple[str, ...]
    simulate: Callable[[np.ndarray, np.ndarray], np.ndarray]  # (theta, u) -> y_hat
    response: Callable[[np.ndarray, np.ndarray], np.ndarray]  # (theta, f_hz) -> H(j w)
    poles: Callable[[np.ndarray], np.ndarray]


def _shift(u: np.ndarray, k: int) -> np.ndarray:
    return np.concatenate([np.zeros(k), u[: u.size - k]]) if k else u


def _parametrise(model: IdentifiedModel) -> _Param | None:
    dt = model.dt_s
    p = model.to_dict()["params"]
    if model.method == "ss":
        num, den = _linear.ss_to_tf(np.array(p["a"]), np.array(p["b"]), np.array(p["c"]), np.array(p["d"]))
        nk, nn = int(p.get("input_delay", 0)), num.size

        def split(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return t[:nn], np.r_[1.0, t[nn:]]

        def sim(t: np.ndarray, u: np.ndarray) -> np.ndarray:
            b, a = split(t)
            return np.asarray(scipy.signal.lfilter(b, a, _shift(u, nk)))

        def resp(t: np.ndarray, f: np.ndarray) -> np.ndarray:
            b, a = split(t)
            z = np.exp(2j * np.pi * f * dt)
            return np.polyval(b, z) / np.polyval(a, z) * z ** (-nk)

        names = tuple(f"num{k}" for k in range(nn)) + tuple(f"den{k}" for k in range(1, den.size))
        return _Param(np.r_[num, den[1:]], names, sim, resp, lambda t: np.roots(split(t)[1]))
    if model.method == "tf":
        num, den = np.array(p["num"], dtype=float), np.array(p["den"], dtype=float)
        nn, nk = num.size, int(p.get("input_delay", 0))

        def build(t: np.ndarray) -> Any:
            return dataclasses.replace(model, num=t[:nn], den=np.r_[1.0, t[nn:]])  # type: ignore[call-arg]

        def resp_c(t: np.ndarray, f: np.ndarray) -> np.ndarray:
            s = 2j * np.pi * f
            return np.polyval(t[:nn], s) / np.polyval(np.r_[1.0, t[nn:]], s) * np.exp(-s * nk * dt)

        names = tuple(f"num{k}" for k in range(nn)) + tuple(f"den{k}" for k in range(1, den.size))
        return _Param(
            np.r_[num, den[1:] / den[0]],
            names,
            lambda t, u: np.asarray(build(t).simulate(u)),
            resp_c,
            lambda t: np.roots(np.r_[1.0, t[nn:]]),
        )
    if model.method == "hw":
        b, f = np.array(p["b"], dtype=float), np.array(p["f"], dtype=float)
        first = int(np.flatnonzero(b)[0]) if np.any(b) else 0  # the delay's leading zeros stay zero
        nb = b.size - first

        def build_hw(t: np.ndarray) -> Any:
            return dataclasses.replace(model, b=np.r_[np.zeros(first), t[:nb]], f=np.r_[1.0, t[nb:]])  # type: ignore[call-arg]

        def resp_hw(t: np.ndarray, fr: np.ndarray) -> np.ndarray:
            zi = np.exp(-2j * np.pi * fr * dt)  # q^-1 on the unit circle
            bb, ff = np.r_[np.zeros(first), t[:nb]], np.r_[1.0, t[nb:]]
            return np.polyval(bb[::-1], zi) / np.polyval(ff[::-1], zi)

        names = tuple(f"b{k}" for k in range(first, b.size)) + tuple(f"f{k}" for k in range(1, f.size))
        return _Param(
            np.r_[b[first:], f[1:]],
            names,
            lambda t, u: np.asarray(build_hw(t).simulate(u)),
            resp_hw,
            lambda t: np.roots(np.r_[1.0, t[nb:]]),
        )
    return None


def _jacobian(par: _Param, u: np.ndarray) -> np.ndarray:
    cols = []
    for k, v in enumerate(par.theta):
        h = 1e-6 * max(abs(v), 1e-3)
        tp, tm = par.theta.copy(), par.theta.copy()
        tp[k] += h
        tm[k] -= h
        cols.append((par.simulate(tp, u) - par.simulate(tm, u)) / (2 * h))
    return np.column_stack(cols)


def estimate_uncertainty(model: IdentifiedModel, u: np.ndarray, y: np.ndarray) -> Uncertainty | None:
    """Covariance of ``model``'s coefficients on its estimation record (deviations ``u``, ``y``); None for NARX."""
    par = _parametrise(model)
    if par is None:
        return None
    y_hat = par.simulate(par.theta, u)
    e = y - y_hat
    d = par.theta.size
    sigma2 = float(e @ e) / max(u.size - d, 1)
    jac = _jacobian(par, u)
    cov = sigma2 * np.linalg.pinv(jac.T @ jac, rcond=1e-12)
    cov = 0.5 * (cov + cov.T)
    return Uncertainty(
        par.names,
        tuple(par.theta.tolist()),
        tuple(np.sqrt(np.maximum(np.diag(cov), 0.0)).tolist()),
        tuple(tuple(r) for r in cov.tolist()),
        float(np.sqrt(sigma2)),
    )


def confidence(model: IdentifiedModel, unc: Uncertainty, frequency_hz: np.ndarray, *, seed: int = 0) -> dict[str, Any]:
    """Bode band (``LEVEL``) and pole cloud of ``model`` from parameter draws.

    Returns
    -------
    dict
        ``frequency_hz``, ``magnitude_db_low/high``, ``phase_deg_low/high``, ``level`` and
        ``pole_draws`` (``[[re, im], ...]`` of every draw's poles: the pole regions).
    """
    par = _parametrise(model)
    assert par is not None
    rng = np.random.default_rng(seed)
    cov = np.array(unc.covariance)
    draws = rng.multivariate_normal(par.theta, cov, size=N_DRAWS, method="eigh")
    f = np.asarray(frequency_hz, dtype=float)
    mags, phases, poles = [], [], []
    for t in draws:
        h = par.response(t, f)
        mags.append(20 * np.log10(np.maximum(np.abs(h), 1e-300)))
        phases.append(np.degrees(np.unwrap(np.angle(h))))
        poles.extend([[float(np.real(z)), float(np.imag(z))] for z in par.poles(t)])
    h0 = par.response(par.theta, f)
    ph0 = np.degrees(np.unwrap(np.angle(h0)))
    phases_arr = np.array(phases)
    phases_arr -= 360.0 * np.round((phases_arr[:, :1] - ph0[:1]) / 360.0)  # same branch as the estimate
    lo, hi = (100 - 100 * LEVEL) / 2, 100 - (100 - 100 * LEVEL) / 2
    return {
        "frequency_hz": f.tolist(),
        "level": LEVEL,
        "magnitude_db_low": np.percentile(mags, lo, axis=0).tolist(),
        "magnitude_db_high": np.percentile(mags, hi, axis=0).tolist(),
        "phase_deg_low": np.percentile(phases_arr, lo, axis=0).tolist(),
        "phase_deg_high": np.percentile(phases_arr, hi, axis=0).tolist(),
        "pole_draws": poles,
    }
