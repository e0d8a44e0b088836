"""Linear output-error (simulation-error) fitting with an analytic Jacobian.

Notes
-----
The model is :math:`\\hat y = \\frac{B(q)}{F(q)} u + \\frac{1}{F(q)} s`, with
:math:`F(q) = 1 + f_1 q^{-1} + \\dots + f_n q^{-n}`, :math:`B(q) = \\sum_k b_k q^{-k}` and
:math:`s` a seed that is non-zero only at :math:`t < n` (it carries the initial state).
The Jacobian columns are filtered, shifted signals:

.. math::

    \\frac{\\partial \\hat y}{\\partial b_k} = q^{-k} \\frac{u}{F},\\quad
    \\frac{\\partial \\hat y}{\\partial f_k} = -q^{-k} \\frac{\\hat y}{F},\\quad
    \\frac{\\partial \\hat y}{\\partial s_k} = q^{-k} \\frac{\\delta}{F},

so one Jacobian costs three ``lfilter`` calls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize
import scipy.signal


def shift(x: np.ndarray, k: int) -> np.ndarray:
    """Delay by ``k`` samples with zero fill, :math:`q^{-k} x`."""
    if k == 0:
        return x
    out = np.zeros_like(x)
    out[k:] = x[:-k]
    return out


def oe_output(b: np.ndarray, f: np.ndarray, u: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """:math:`B/F\\,u + s/F`; ``f`` is the monic denominator [1, f_1, .., f_n]."""
    y = np.asarray(scipy.signal.lfilter(b, f, u))
    if seed.size:
        s = np.zeros_like(u)
        s[: seed.size] = seed[: u.shape[0]]
        y = y + scipy.signal.lfilter([1.0], f, s)
    return y


def arx_fit(u: np.ndarray, y: np.ndarray, n_poles: int, n_b: int, delay: int) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares ARX :math:`F(q) y = B(q) u + e`.

    Returns ``b`` of length ``delay + n_b`` (first ``delay`` entries zero) and monic ``f`` of
    length ``n_poles + 1``.
    """
    start = max(n_poles, delay + n_b - 1)
    rows = []
    for k in range(1, n_poles + 1):
        rows.append(-y[start - k : y.shape[0] - k])
    for k in range(delay, delay + n_b):
        rows.append(u[start - k : u.shape[0] - k])
    phi = np.column_stack(rows)
    theta = np.linalg.lstsq(phi, y[start:], rcond=None)[0]
    f = np.concatenate([[1.0], theta[:n_poles]])
    b = np.concatenate([np.zeros(delay), theta[n_poles:]])
    return b, f


def stabilised(f: np.ndarray, radius: float = 0.99) -> np.ndarray:
    """Monic polynomial with roots outside ``radius`` reflected to ``radius**2 / conj(r)``."""
    if f.size <= 1:
        return f
    roots = np.roots(f)
    mag = np.abs(roots)
    outside = mag >= radius
    if not np.any(outside):
        return f
    roots[outside] = radius**2 / np.conj(roots[outside])
    return np.real(np.poly(roots))


def numerator_fit(u: np.ndarray, y: np.ndarray, f: np.ndarray, n_b: int, delay: int) -> np.ndarray:
    r"""Least-squares B for fixed F in :math:`y = B/F\,u` (linear in B)."""
    u_f = scipy.signal.lfilter([1.0], f, u)
    phi = np.column_stack([shift(u_f, k) for k in range(delay, delay + n_b)])
    theta = np.linalg.lstsq(phi, y, rcond=None)[0]
    return np.concatenate([np.zeros(delay), theta])


@dataclass(frozen=True)
class OEResult:
    """Output of :func:`refine_oe`."""

    b: np.ndarray
    f: np.ndarray
    seed: np.ndarray
    converged: bool
    message: str
    n_evaluations: int


def stable(f: np.ndarray) -> bool:
    """True when all roots of the monic polynomial ``f`` lie inside the unit circle."""
    return f.size <= 1 or bool(np.max(np.abs(np.roots(f))) < 1.0)


def refine_oe(u: np.ndarray, y: np.ndarray, b0: np.ndarray, f0: np.ndarray, *, delay: int = 0, fit_seed: bool = True, max_nfev: int = 100) -> OEResult:
    """Minimise :math:`\\sum (y - \\hat y)^2` over B, F (and the seed) from (b0, f0).

    Entries ``b[:delay]`` stay zero. A step that makes F unstable is penalised, so the
    result is stable whenever ``f0`` is.
    """
    n = f0.size - 1
    nb = b0.size
    n_seed = n if fit_seed else 0
    scale = float(np.std(y)) or 1.0
    n_samples = y.shape[0]
    impulse = np.zeros(n_samples)
    impulse[0] = 1.0

    def unpack(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        f = np.concatenate([[1.0], theta[:n]])
        b = np.concatenate([np.zeros(delay), theta[n : n + nb - delay]])
        return b, f, theta[n + nb - delay :]

    def resid(theta: np.ndarray) -> np.ndarray:
        b, f, seed = unpack(theta)
        if not stable(f):
            return np.full(n_samples, 1e3)
        return (oe_output(b, f, u, seed) - y) / scale

    def jac(theta: np.ndarray) -> np.ndarray:
        b, f, seed = unpack(theta)
        cols = np.empty((n_samples, theta.size))
        if not stable(f):
            return np.zeros((n_samples, theta.size))
        y_hat = oe_output(b, f, u, seed)
        y_f = scipy.signal.lfilter([1.0], f, y_hat)
        u_f = scipy.signal.lfilter([1.0], f, u)
        h = scipy.signal.lfilter([1.0], f, impulse)
        for k in range(1, n + 1):
            cols[:, k - 1] = -shift(y_f, k)
        for j, k in enumerate(range(delay, nb)):
            cols[:, n + j] = shift(u_f, k)
        for k in range(n_seed):
            cols[:, n + nb - delay + k] = shift(h, k)
        return cols / scale

    # Seed start: the exact zero-initial-state seed (0) is a safe start for a stable F.
    theta0 = np.concatenate([f0[1:], b0[delay:], np.zeros(n_seed)])
    sol = scipy.optimize.least_squares(resid, theta0, jac=jac, method="lm", max_nfev=max_nfev, xtol=1e-10, ftol=1e-10)
    b, f, seed = unpack(sol.x)
    ok = bool(sol.status > 0) and stable(f)
    if float(np.sum(resid(sol.x) ** 2)) > float(np.sum(resid(theta0) ** 2)):
        b, f, seed = unpack(theta0)
        ok = False
    return OEResult(b=b, f=f, seed=seed, converged=ok, message=str(sol.message), n_evaluations=int(sol.nfev))


#: Longest input delay searched by :func:`estimate_delay` when none is given, s.
MAX_AUTO_DELAY_S = 0.1


def linear_oe(u: np.ndarray, y: np.ndarray, n: int, delay: int, *, max_nfev: int = 50) -> OEResult:
    """Output-error model ``B/F`` of order ``n`` (n + 1 B coefficients) after ``delay`` samples.

    ARX start, stabilised, numerator refitted, then :func:`refine_oe` (no seed: the record
    is taken to start at rest).
    """
    b0, f0 = arx_fit(u, y, n, n + 1, delay)
    f0 = stabilised(f0)
    b0 = numerator_fit(u, y, f0, n + 1, delay)
    return refine_oe(u, y, b0, f0, delay=delay, fit_seed=False, max_nfev=max_nfev)


def check_delay(nk: object, name: str = "nk") -> int | None:
    """Validate an input-delay option: a non-negative integer or ``"auto"`` (returns None)."""
    from engine_core.errors import ConfigError  # local: keep this module's imports numeric

    if nk == "auto":
        return None
    if isinstance(nk, bool) or not isinstance(nk, (int, np.integer)) or nk < 0:
        raise ConfigError(name, f"must be a non-negative integer number of samples or 'auto', got {nk!r}")
    return int(nk)


def estimate_delay(u: np.ndarray, y: np.ndarray, dt_s: float, *, n: int = 2, max_delay: int | None = None) -> int:
    """Input delay (samples) giving the best free-run fit of a 2nd-order output-error model.

    Every delay 0..``max_delay`` (default :data:`MAX_AUTO_DELAY_S` / dt) is fitted
    (:func:`linear_oe`, a few iterations each) and the one with the lowest simulation
    error on the record wins; a larger delay must lower the error by 0.5 % to be chosen,
    so a delay-free plant keeps 0. Cross-correlation is not used: with a low-pass plant
    its peak sits at the group delay, not at the dead time.
    """
    top = max_delay if max_delay is not None else max(round(MAX_AUTO_DELAY_S / dt_s), 1)
    top = max(0, min(top, u.shape[0] // 20))
    best_k, best_cost = 0, np.inf
    for k in range(top + 1):
        res = linear_oe(u, y, n, k, max_nfev=6)
        cost = float(np.sum((oe_output(res.b, res.f, u, np.zeros(0)) - y) ** 2))
        if cost < 0.995 * best_cost:
            best_k, best_cost = k, cost
    return best_k
