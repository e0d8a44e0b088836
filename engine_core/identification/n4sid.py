"""Discrete state-space identification: N4SID subspace step plus simulation-error refinement.

Notes
-----
Model (paper Eq. 19, discrete time, innovation form):

.. math::

    x(t+1) = A x(t) + B u(t) + K e(t), \\qquad y(t) = C x(t) + D u(t) + e(t).

Subspace step (Van Overschee and De Moor's N4SID, unit weights): with block-Hankel matrices
of past inputs/outputs :math:`W_p = [U_p; Y_p]` and future :math:`U_f, Y_f`, the oblique
projection :math:`O = Y_f /_{U_f} W_p` is computed from an LQ factorisation; its SVD gives
the order (largest gap of the singular values when ``order=None``) and the extended
observability matrix :math:`\\Gamma = U_1 S_1^{1/2}`, from which :math:`C = \\Gamma_{1}` and
:math:`A = \\Gamma_{\\uparrow}^{+}\\Gamma_{\\downarrow}`. B, D and the initial state then
follow from one linear least-squares problem on the simulated output.

Refinement (like MATLAB ``ssest`` after ``n4sid``): the model is rewritten as the
transfer function :math:`B(q)/F(q)` (observer form) with an initial-state seed and
:math:`\\sum (y-\\hat y)^2` of the free-run simulation is minimised by Levenberg-Marquardt
with an analytic Jacobian (:mod:`engine_core.identification._oe`). A subspace estimate is
biased when the input is not white (a chirp is the textbook case); the refinement removes
that bias. K is fitted last on the one-step prediction error.

References
----------
Ozkan and Erbatur (2026), Appl. Sci. 16, 4037, Eq. (19).
P. Van Overschee, B. De Moor, "N4SID", Automatica 30(1), 1994.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg
import scipy.signal

from engine_core.errors import ConfigError, DataError
from engine_core.identification import _linear, _oe
from engine_core.identification._data import check_min_samples
from engine_core.identification._linear_model import DiscreteLinearModel
from engine_core.identification.base import MODEL_CLASSES, freeze
from engine_core.identification.metrics import FitReport

#: Largest order considered when ``order=None``.
MAX_AUTO_ORDER = 10


@dataclass(frozen=True, eq=False, kw_only=True)
class StateSpaceModel(DiscreteLinearModel):
    """Discrete SISO state-space model (paper Eq. 19).

    Attributes
    ----------
    a, b, c, d : ndarray
        Shapes (n, n), (n, 1), (1, n), (1, 1); output units per input unit for D.
        These describe the delay-free part of order n.
    x0 : ndarray, shape (n,)
        Initial state estimated on the estimation record (used for its fit only;
        :meth:`simulate` starts from rest unless ``y_init`` is given).
    k : ndarray, shape (n + input_delay, 1)
        Observer gain of the full (delay-augmented) model, used by :meth:`predict`.
    input_delay : int
        Pure input delay :math:`n_k` in samples, :math:`y = q^{-n_k} G(q) u`; 0 is the
        paper's Eq. (19). :meth:`discrete_matrices` (and so :meth:`simulate`,
        :meth:`make_stepper`, :meth:`to_control`, :attr:`poles`, :attr:`zeros`) is the full
        model of order n + n_k: the delay is a shift chain in front of (A, B, C, D), which
        adds n_k poles at z = 0 and no finite zero.
    """

    method = "ss"

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    x0: np.ndarray
    k: np.ndarray = field(default_factory=lambda: np.zeros((0, 1)))
    input_delay: int = 0

    def discrete_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B, C, D)`` with the input delay as a shift register in front."""
        return with_input_delay(self.a, self.b, self.c, self.d, self.input_delay)

    @property
    def k_gain(self) -> np.ndarray:
        """The innovation (Kalman) gain ``K``."""
        return self.k

    @property
    def order(self) -> int:
        """State dimension n of the delay-free part (the full model has n + input_delay)."""
        return int(self.a.shape[0])

    @property
    def zeros(self) -> np.ndarray:
        """Discrete zeros (z-plane); those of the delay-free part, as the delay adds none.

        Computed from (a, b, c, d) rather than from the augmented realisation, whose
        numerator has round-off leading coefficients that would show as huge spurious zeros.
        """
        num, _ = _linear.ss_to_tf(self.a, self.b, self.c, self.d)
        nz = np.trim_zeros(num, "f")
        return np.roots(nz) if nz.size > 1 else np.zeros(0, dtype=complex)

    def estimation_output(self, u: np.ndarray) -> tuple[np.ndarray, bool]:
        """Simulated output on the estimation input from the identified initial state, and whether it diverged."""
        return _linear.simulate(self.a, self.b, self.c, self.d, _oe.shift(u, self.input_delay), self.x0), False

    def _params_to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {name: getattr(self, name).tolist() for name in ("a", "b", "c", "d", "x0", "k")}
        out["input_delay"] = int(self.input_delay)
        return out

    @classmethod
    def _params_from_dict(cls, d: Mapping[str, Any]) -> dict[str, Any]:
        n = len(d["x0"])
        return {
            "a": freeze(np.reshape(d["a"], (n, n))),
            "b": freeze(np.reshape(d["b"], (n, 1))),
            "c": freeze(np.reshape(d["c"], (1, n))),
            "d": freeze(np.reshape(d["d"], (1, 1))),
            "x0": freeze(np.reshape(d["x0"], (n,))),
            "k": freeze(np.reshape(d["k"], (-1, 1))),
            "input_delay": int(d.get("input_delay", 0)),
        }


MODEL_CLASSES["ss"] = StateSpaceModel


def with_input_delay(
    a_mat: np.ndarray, b_mat: np.ndarray, c_mat: np.ndarray, d_mat: np.ndarray, nk: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Realisation of :math:`q^{-n_k} G` with a shift chain ``[x; u(t-1); ..; u(t-n_k)]``."""
    if nk == 0:
        return a_mat, b_mat, c_mat, d_mat
    n = a_mat.shape[0]
    a_aug = np.zeros((n + nk, n + nk))
    a_aug[:n, :n] = a_mat
    a_aug[:n, n + nk - 1] = b_mat[:, 0]
    a_aug[n + 1 :, n : n + nk - 1] = np.eye(nk - 1)
    b_aug = np.zeros((n + nk, 1))
    b_aug[n, 0] = 1.0
    c_aug = np.zeros((1, n + nk))
    c_aug[0, :n] = c_mat[0]
    c_aug[0, n + nk - 1] = d_mat[0, 0]
    return a_aug, b_aug, c_aug, np.zeros((1, 1))


def _hankel(x: np.ndarray, first: int, rows: int, cols: int) -> np.ndarray:
    """Block-Hankel matrix ``H[r, c] = x[first + r + c]``, shape (rows, cols)."""
    return np.lib.stride_tricks.sliding_window_view(x[first : first + rows + cols - 1], cols)[:rows]


#: Block-Hankel matrices larger than this many entries are reduced through their Gram matrix
#: accumulated over column blocks (the 4i x j matrix is never formed); smaller ones by QR.
HANKEL_QR_ENTRIES = 4_000_000
#: Columns per block of that accumulation.
HANKEL_BLOCK = 65_536


def _hankel_blocks(u: np.ndarray, y: np.ndarray, i: int, lo: int, hi: int) -> np.ndarray:
    """Columns lo..hi-1 of the stacked block-Hankel matrix [U_f; U_p; Y_p; Y_f], shape (4i, hi - lo)."""
    cols = hi - lo
    return np.vstack([_hankel(u, i + lo, i, cols), _hankel(u, lo, i, cols), _hankel(y, lo, i, cols), _hankel(y, i + lo, i, cols)])


def _hankel_lower(u: np.ndarray, y: np.ndarray, i: int, j: int) -> np.ndarray:
    """Lower-triangular L with :math:`L L^T = H H^T / j` for the stacked block-Hankel H (4i x j).

    Up to :data:`HANKEL_QR_ENTRIES` entries, L is the transposed R factor of a QR of
    :math:`H^T/\\sqrt{j}` (the LQ factorisation of N4SID).  Beyond, the Gram matrix
    :math:`H H^T` is accumulated over column blocks and L is its Cholesky factor: the same L
    (up to column signs, which the oblique projection does not see) in O(i^2) memory instead
    of O(i N); a relative jitter of 1e-13 on the diagonal keeps a rank-deficient Gram matrix
    factorisable.
    """
    if 4 * i * j <= HANKEL_QR_ENTRIES:
        stack = _hankel_blocks(u, y, i, 0, j) / np.sqrt(j)
        return np.asarray(scipy.linalg.qr(stack.T, mode="r", check_finite=False)[0][: 4 * i, : 4 * i].T)
    gram = np.zeros((4 * i, 4 * i))
    for lo in range(0, j, HANKEL_BLOCK):
        block = _hankel_blocks(u, y, i, lo, min(j, lo + HANKEL_BLOCK))
        gram += block @ block.T
    gram /= j
    gram[np.diag_indices_from(gram)] += 1e-13 * float(np.trace(gram)) / gram.shape[0]
    return np.asarray(scipy.linalg.cholesky(gram, lower=True, check_finite=False))


def subspace_observability(u: np.ndarray, y: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Left singular vectors and singular values of the weighted oblique projection.

    Returns ``(u_svd, s)`` with shapes (horizon, horizon) and (horizon,).
    """
    i = horizon
    j = u.shape[0] - 2 * i + 1
    lower = _hankel_lower(u, y, i, j)
    l_z = lower[: 3 * i, : 3 * i]
    l_yz = lower[3 * i :, : 3 * i]
    # Regression of Y_f on [U_f; W_p]; the W_p part of it is the oblique projection.
    theta = np.linalg.lstsq(l_z.T, l_yz.T, rcond=None)[0].T
    oblique = theta[:, i:] @ lower[i : 3 * i, : 3 * i]
    u_svd, s, _ = np.linalg.svd(oblique, full_matrices=False)
    return u_svd, s


def choose_order(s: np.ndarray, max_order: int) -> int:
    """Order at the largest gap :math:`\\log(s_n / s_{n+1})`, n = 1..max_order."""
    top = min(max_order, s.size - 1)
    if top < 1:
        return 1
    ratios = np.log(np.maximum(s[:top], 1e-300)) - np.log(np.maximum(s[1 : top + 1], 1e-300))
    return int(np.argmax(ratios)) + 1


def _input_response_regressors(a_mat: np.ndarray, c_mat: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Columns: outputs for B = e_i (i < n), D = 1, and x0 = e_i; shape (N, 2n+1)."""
    n = a_mat.shape[0]
    cols = []
    zero_d = np.zeros((1, 1))
    for i in range(n):
        e_i = np.zeros((n, 1))
        e_i[i, 0] = 1.0
        cols.append(_linear.simulate(a_mat, e_i, c_mat, zero_d, u))
    cols.append(u)
    den = np.real(np.poly(a_mat))
    for i in range(n):
        x_i = np.zeros(n)
        x_i[i] = 1.0
        cols.append(_linear.free_response(a_mat, c_mat, den, x_i, u.shape[0]))
    return np.column_stack(cols)


def _estimate_x0(a_mat: np.ndarray, c_mat: np.ndarray, free: np.ndarray) -> np.ndarray:
    """State whose zero-input response matches ``free`` over its first samples."""
    n = a_mat.shape[0]
    length = min(max(4 * n, 20), free.size)
    obs = np.empty((length, n))
    a_pow = np.eye(n)
    for t in range(length):
        obs[t] = c_mat[0] @ a_pow
        a_pow = a_mat @ a_pow
    return np.asarray(np.linalg.lstsq(obs, free[:length], rcond=None)[0])


#: Names of the two refinement starts of :func:`_refine`, in order.
REFINEMENT_STARTS = ("subspace", "arx")


def _refine(
    u: np.ndarray, y: np.ndarray, num: np.ndarray, den: np.ndarray, max_nfev: int
) -> tuple[_oe.OEResult, str, list[float]]:
    """Simulation-error refinement from the subspace model and from an ARX model; best wins.

    Returns the winner, the name of its start (:data:`REFINEMENT_STARTS`) and both costs.

    Unstable starting points are stabilised by reflecting their poles (and the numerator
    refitted), because on a chirp the subspace estimate is often unstable.
    """
    n = den.size - 1
    starts = []
    for index, f0 in enumerate((den, _oe.arx_fit(u, y, n, n + 1, 0)[1])):
        f_s = _oe.stabilised(f0)
        keep_num = index == 0 and f_s is f0
        starts.append((num if keep_num else _oe.numerator_fit(u, y, f_s, n + 1, 0), f_s))
    results = [_oe.refine_oe(u, y, b0, f0, max_nfev=max_nfev) for b0, f0 in starts]
    costs = [float(np.sum((_oe.oe_output(r.b, r.f, u, r.seed) - y) ** 2)) for r in results]
    best = int(np.argmin(costs))
    return results[best], REFINEMENT_STARTS[best], costs


def fit_state_space(
    u: np.ndarray,
    y: np.ndarray,
    dt_s: float,
    *,
    order: int | None = 2,
    horizon: int | None = None,
    refine: bool = True,
    max_nfev: int = 60,
    nk: int | str = 0,
) -> tuple[dict[str, Any], FitReport]:
    """N4SID (+ refinement) on a checked, decimated record.

    Parameters
    ----------
    u, y : ndarray, shape (n_samples,)
        Input and output deviations at sample time ``dt_s``.
    dt_s : float
        Sample time, s.
    order : int or None
        State dimension; None picks it from the singular values (1..10).
    horizon : int or None
        Past = future block-Hankel horizon, samples; None uses ``max(10, 2 * order)``
        (``2 * 10`` when the order is automatic).
    refine : bool
        Follow the subspace step by simulation-error refinement.
    max_nfev : int
        Iteration budget of the refinement.
    nk : int or "auto"
        Pure input delay in samples, prepended to the order-n model (the subspace step and
        the refinement see the input shifted by nk). 0 (default) is the paper's Eq. (19);
        ``"auto"`` picks it by :func:`~engine_core.identification._oe.estimate_delay`
        (best free-run fit of a 2nd-order output-error model over 0..0.1 s). The bench
        experiment uses ``"auto"``.

    Returns
    -------
    params : dict
        Keyword arguments of :class:`StateSpaceModel` (a, b, c, d, x0, k, input_delay).
    report : FitReport
        Preliminary report: converged, warnings, singular values, order, horizons,
        input_delay.
    """
    if order is not None and (isinstance(order, bool) or int(order) != order or order < 1):
        raise ConfigError("order", f"must be a positive integer or None, got {order!r}")
    i = int(horizon) if horizon is not None else max(10, 2 * (order or MAX_AUTO_ORDER))
    if i < 2:
        raise ConfigError("horizon", f"must be at least 2 samples, got {i}")
    if order is not None and order > i:
        raise DataError(
            f"order {order} above the Hankel rank: the block-Hankel horizon {i} allows at most order {i}; increase 'horizon'"
        )
    check_min_samples(u.shape[0], 2 * i + 4 * i, f"a subspace horizon of {i}")
    delay = _oe.check_delay(nk)
    if delay is None:
        delay = _oe.estimate_delay(u, y, dt_s)
    u_full = u
    u = _oe.shift(u, delay)
    u_svd, s = subspace_observability(u, y, i)
    n = choose_order(s, min(MAX_AUTO_ORDER, i - 1)) if order is None else int(order)
    if s[n - 1] <= 1e-12 * s[0]:
        rank = int(np.count_nonzero(s > 1e-12 * s[0]))
        raise DataError(
            f"order {n} above the Hankel rank {rank} of the data (singular values "
            f"{s[: n + 1].tolist()}): the data do not support this order"
        )
    gamma = u_svd[:, :n] * np.sqrt(s[:n])
    c_mat = gamma[:1]
    a_mat = np.linalg.lstsq(gamma[:-1], gamma[1:], rcond=None)[0]
    warnings: list[str] = []
    lam, vec = np.linalg.eig(a_mat)
    if np.max(np.abs(lam)) >= 1.0:
        warnings.append("subspace estimate is unstable (a pole on or outside the unit circle); poles reflected")
        lam = np.where(np.abs(lam) >= 0.99, 0.99**2 / np.conj(lam), lam)
        a_mat = np.real(vec @ np.diag(lam) @ np.linalg.inv(vec))
    theta = np.linalg.lstsq(_input_response_regressors(a_mat, c_mat, u), y, rcond=None)[0]
    b_mat = theta[:n].reshape(n, 1)
    d_mat = theta[n : n + 1].reshape(1, 1)
    x0 = theta[n + 1 :]
    converged = True
    start = None
    if refine:
        res, start, costs = _refine(u, y, *_linear.ss_to_tf(a_mat, b_mat, c_mat, d_mat), max_nfev)
        start = f"{start} (refined simulation error: subspace start {costs[0]:.6g}, ARX start {costs[1]:.6g})"
        converged = res.converged
        if not res.converged:
            warnings.append(f"simulation-error refinement did not converge: {res.message}")
        a_mat, b_mat, c_mat, d_mat = _linear.tf_to_observer_ss(res.b, res.f)
        free = _oe.oe_output(np.zeros(1), res.f, np.zeros(u.shape[0]), res.seed)
        x0 = _estimate_x0(a_mat, c_mat, free)
    k_gain = _linear.fit_delayed_observer_gain(a_mat, b_mat, c_mat, d_mat, delay, u_full, y)
    params = {
        "a": freeze(a_mat),
        "b": freeze(b_mat),
        "c": freeze(c_mat),
        "d": freeze(d_mat),
        "x0": freeze(x0),
        "k": freeze(k_gain),
        "input_delay": delay,
    }
    report = FitReport(
        converged=converged,
        warnings=tuple(warnings),
        singular_values=tuple(float(v) for v in s),
        order=n,
        horizons=(i, i),
        input_delay=delay,
        refinement_start=start,
    )
    return params, report
