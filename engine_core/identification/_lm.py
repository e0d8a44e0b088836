"""Levenberg-Marquardt on the normal equations: steps cost O(p^3), not O(N p^2).

Notes
-----
For residuals :math:`r(\\theta) \\in \\mathbb{R}^N` with Jacobian :math:`J`, each step solves

.. math::

    (J^T J + \\lambda\\,\\mathrm{diag}(J^T J))\\,\\delta = -J^T r,

Marquardt's scaled damping. The caller supplies :math:`J^T J` and :math:`J^T r` (it may
accumulate them over blocks of samples, or from lagged products of a few filtered signals),
so the optimiser itself never holds an N-by-p matrix and its linear algebra does not grow
with the record; MINPACK's ``lmder`` (``scipy.optimize.least_squares(method="lm")``) QR-factorises
the full N-by-p Jacobian at every step. A rejected step raises :math:`\\lambda` by 4, an
accepted one lowers it by 3; the start, 1e-6, is nearly Gauss-Newton (as MINPACK's wide
initial trust region), so a few evaluations go as far as MINPACK's do.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LMResult:
    """Output of :func:`levenberg_marquardt`.

    Attributes
    ----------
    x : ndarray, shape (p,)
        Best parameters found.
    cost : float
        :math:`\\tfrac12 \\lVert r(x) \\rVert^2`.
    converged : bool
        A tolerance was met (False: the evaluation budget ran out first).
    message : str
    nfev : int
        Residual evaluations spent (normal-equation evaluations not counted).
    """

    x: np.ndarray
    cost: float
    converged: bool
    message: str
    nfev: int


def levenberg_marquardt(
    resid: Callable[[np.ndarray], np.ndarray],
    normal: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
    theta0: np.ndarray,
    *,
    max_nfev: int,
    ftol: float = 1e-10,
    xtol: float = 1e-10,
) -> LMResult:
    """Minimise :math:`\\lVert r(\\theta)\\rVert^2` from ``theta0``.

    Parameters
    ----------
    resid : callable
        ``resid(theta) -> r``, shape (N,).
    normal : callable
        ``normal(theta, r) -> (JtJ, Jtr)`` at ``theta`` with its residual ``r``; shapes
        (p, p) and (p,).
    theta0 : ndarray, shape (p,)
    max_nfev : int
        Budget of residual evaluations.
    ftol, xtol : float
        Stop when an accepted step lowers the cost by less than ``ftol`` relative, or moves
        the parameters by less than ``xtol`` relative.
    """
    theta = np.array(theta0, dtype=float)
    r = resid(theta)
    cost = 0.5 * float(r @ r)
    nfev = 1
    lam = 1e-6
    while nfev < max_nfev:
        jtj, jtr = normal(theta, r)
        diag = np.maximum(np.diag(jtj).copy(), 1e-12 * max(float(np.max(np.diag(jtj))), 1e-300))
        d = np.sqrt(diag)
        unit = jtj / np.outer(d, d)  # Jacobi-scaled: unit diagonal, so lam is relative per parameter
        accepted = False
        while nfev < max_nfev:
            # SVD of the small system: rank-safe when parameters are nearly dependent
            step = np.linalg.lstsq(unit + lam * np.eye(theta.size), -jtr / d, rcond=1e-15)[0] / d
            trial = theta + step
            r_trial = resid(trial)
            nfev += 1
            cost_trial = 0.5 * float(r_trial @ r_trial)
            if np.isfinite(cost_trial) and cost_trial < cost:
                accepted = True
                break
            lam *= 4.0
            if lam > 1e16:
                return LMResult(theta, cost, True, "no step lowers the cost (local minimum)", nfev)
        if not accepted:
            break
        small_f = cost - cost_trial <= ftol * cost
        small_x = float(np.linalg.norm(step)) <= xtol * (xtol + float(np.linalg.norm(theta)))
        theta, r, cost = trial, r_trial, cost_trial
        lam = max(lam / 3.0, 1e-12)
        if small_f or small_x:
            return LMResult(theta, cost, True, "ftol met" if small_f else "xtol met", nfev)
    return LMResult(theta, cost, False, f"evaluation budget of {max_nfev} used up", nfev)
