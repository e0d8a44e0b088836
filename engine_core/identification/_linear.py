"""Discrete-time SISO linear-system kernels shared by the linear and block-oriented models.

Notes
-----
The state-space form is paper Eq. (19) in discrete time,

.. math::

    x(t+1) = A x(t) + B u(t) + K e(t), \\qquad y(t) = C x(t) + D u(t) + e(t).

Simulation goes through the transfer function :math:`b(z)/a(z)` and
``scipy.signal.lfilter`` (a compiled loop); the free response :math:`C A^t x_0` obeys the
same recursion :math:`a(q) y = 0` and is produced by ``lfilter`` from a short seed.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.signal

from engine_core.identification._lm import levenberg_marquardt
from engine_core.identification._oe import decay_length


def ss_to_tf(a_mat: np.ndarray, b_mat: np.ndarray, c_mat: np.ndarray, d_mat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator (descending powers of z, monic) of a SISO system."""
    n = a_mat.shape[0]
    den = np.real(np.poly(a_mat)) if n else np.ones(1)
    num = np.zeros(n + 1)
    # b(z) = det(zI - A + B C) - det(zI - A) + D det(zI - A): the rank-one determinant
    # identity, cheaper and better conditioned than scipy's per-column ss2tf for SISO.
    if n:
        num = np.real(np.poly(a_mat - b_mat @ c_mat)) - den
    num = num + float(d_mat[0, 0]) * den
    return num, den


def tf_to_observer_ss(num: np.ndarray, den: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Observer canonical realisation of :math:`b(q^{-1})/a(q^{-1})` (monic ``den``).

    ``num`` and ``den`` are coefficient lists in powers of :math:`q^{-1}` (lfilter order);
    the shorter one is zero-padded.
    """
    n = max(num.size, den.size) - 1
    num = np.concatenate([num, np.zeros(n + 1 - num.size)])
    den = np.concatenate([den, np.zeros(n + 1 - den.size)])
    d0 = num[0]
    b_rest = num[1:] - d0 * den[1:]
    a_mat = np.zeros((n, n))
    a_mat[:, 0] = -den[1:]
    a_mat[: n - 1, 1:] = np.eye(n - 1)
    return a_mat, b_rest.reshape(n, 1), np.eye(1, n), np.array([[d0]])


def free_response(a_mat: np.ndarray, c_mat: np.ndarray, den: np.ndarray, x0: np.ndarray, n_samples: int) -> np.ndarray:
    """Zero-input response :math:`C A^t x_0`, t = 0..n_samples-1, shape (n_samples,)."""
    n = a_mat.shape[0]
    if n == 0 or not np.any(x0):
        return np.zeros(n_samples)
    head = np.empty(n)
    x = x0.astype(float)
    for k in range(n):
        head[k] = float(c_mat[0] @ x)
        x = a_mat @ x
    length = max(decay_length(den, n_samples), min(n, n_samples))
    seed = np.zeros(length)
    m = min(n, n_samples)
    # seed[k] = sum_j den[j] head[k-j] makes lfilter([1], den, seed) reproduce head exactly.
    seed[:m] = np.convolve(den, head)[:m]
    out = np.zeros(n_samples)
    out[:length] = scipy.signal.lfilter([1.0], den, seed)  # zero after it decays (no subnormal floats)
    return out


def simulate(
    a_mat: np.ndarray, b_mat: np.ndarray, c_mat: np.ndarray, d_mat: np.ndarray, u: np.ndarray, x0: np.ndarray | None = None
) -> np.ndarray:
    """Free-run output for input ``u`` (shape (n_samples,)) from state ``x0`` (default 0)."""
    num, den = ss_to_tf(a_mat, b_mat, c_mat, d_mat)
    y = np.asarray(scipy.signal.lfilter(num, den, u))
    if x0 is not None:
        y = y + free_response(a_mat, c_mat, den, x0, u.shape[0])
    return y


def state_from_past_outputs(
    a_mat: np.ndarray, b_mat: np.ndarray, c_mat: np.ndarray, d_mat: np.ndarray, y_past: np.ndarray, u_hold: float
) -> np.ndarray:
    """State at t = 0 that reproduces past outputs ``y_past`` (most recent last).

    The input before t = 0 is taken as held at ``u_hold``; the earliest state of the window
    is found by least squares (exact for ``len(y_past) >= n`` and an observable pair).
    """
    n = a_mat.shape[0]
    length = y_past.shape[0]
    obs = np.empty((length, n))
    forced = np.empty(length)
    a_pow = np.eye(n)
    x_forced = np.zeros(n)
    for j in range(length):
        obs[j] = c_mat[0] @ a_pow
        forced[j] = float(c_mat[0] @ x_forced) + float(d_mat[0, 0]) * u_hold
        a_pow = a_mat @ a_pow
        x_forced = a_mat @ x_forced + b_mat[:, 0] * u_hold
    xs = np.linalg.lstsq(obs, y_past - forced, rcond=None)[0]
    return np.asarray(a_pow @ xs + x_forced)


def initial_state(
    a_mat: np.ndarray, b_mat: np.ndarray, c_mat: np.ndarray, d_mat: np.ndarray, u: np.ndarray, y_init: float | np.ndarray | None
) -> np.ndarray | None:
    """State for ``simulate(u, y_init=...)``: None (rest) or from past outputs."""
    if y_init is None:
        return None
    y_past = np.atleast_1d(np.asarray(y_init, dtype=float))
    n = a_mat.shape[0]
    if y_past.shape[0] == 1:
        y_past = np.repeat(y_past, max(n, 1))
    return state_from_past_outputs(a_mat, b_mat, c_mat, d_mat, y_past, float(u[0]))


def predictor_outputs(
    a_mat: np.ndarray,
    b_mat: np.ndarray,
    c_mat: np.ndarray,
    d_mat: np.ndarray,
    k_gain: np.ndarray,
    u: np.ndarray,
    y: np.ndarray,
    horizon: int,
) -> np.ndarray:
    """k-step-ahead prediction :math:`\\hat y(t|t-k)` with the observer gain ``k_gain``.

    The one-step predictor runs :math:`\\hat x(t+1) = (A-KC)\\hat x + (B-KD)u + K y`; the
    k-step prediction propagates :math:`\\hat x(t-k+1|t-k)` open loop for k-1 samples.
    Samples with ``t < k`` use the predictor from rest.
    """
    n = a_mat.shape[0]
    n_samples = u.shape[0]
    a_obs = a_mat - k_gain @ c_mat
    b_obs = np.hstack([b_mat - k_gain @ d_mat, k_gain])
    x_hat = np.zeros((n_samples, n))
    if n:
        for i in range(n):
            # Each state of the observer is a filtered version of u and y.
            e_i = np.zeros((1, n))
            e_i[0, i] = 1.0
            zero = np.zeros((1, 1))
            nu, de = ss_to_tf(a_obs, b_obs[:, [0]], e_i, zero)
            ny, _ = ss_to_tf(a_obs, b_obs[:, [1]], e_i, zero)
            x_hat[:, i] = scipy.signal.lfilter(nu, de, u) + scipy.signal.lfilter(ny, de, y)
    x_cur = x_hat
    for _ in range(horizon - 1):
        # x(t+1|t-k) from x(t|t-k) for all t at once; the row shift moves t by one.
        nxt = x_cur @ a_mat.T + np.outer(u, b_mat[:, 0])
        x_cur = np.vstack([np.zeros((1, n)), nxt[:-1]])
    return np.asarray(x_cur @ c_mat[0] + float(d_mat[0, 0]) * u)


def fit_observer_gain(
    a_mat: np.ndarray, b_mat: np.ndarray, c_mat: np.ndarray, d_mat: np.ndarray, u: np.ndarray, y: np.ndarray
) -> np.ndarray:
    """Observer gain K (shape (n, 1)) minimising the one-step prediction error.

    A, B, C, D stay fixed; only K is fitted. The prediction error is the simulation residual
    :math:`v = y - G u` through the inverse noise model,

    .. math::

        e = H^{-1} v, \\qquad H(z) = 1 + C (zI - A)^{-1} K = \\frac{\\det(zI - A + KC)}{\\det(zI - A)},

    and the numerator :math:`a(z) + c(z)` is affine in K (the matrix determinant lemma), so K
    is fitted as the n coefficients of :math:`c` with an analytic Jacobian
    (:math:`\\partial e / \\partial c_k = -q^{-k} e / (a + c)`): one ``lfilter`` per
    evaluation and two per step, on the p-by-p normal equations
    (:mod:`~engine_core.identification._lm`). ``A - K C`` stays stable (a step that leaves
    the unit disc is rejected); K = 0 is kept when nothing is better.
    """
    n = a_mat.shape[0]
    if n == 0:
        return np.zeros((0, 1))
    scale = float(np.std(y)) or 1.0
    v = (y - simulate(a_mat, b_mat, c_mat, d_mat, u)) / scale
    den = np.real(np.poly(a_mat))
    # column i: the c(z) coefficients of K = e_i, c = det(zI - A + e_i C) - det(zI - A)
    m_mat = np.column_stack([np.real(np.poly(a_mat - np.eye(n)[:, [i]] @ c_mat))[1:] - den[1:] for i in range(n)])

    def stable(cv: np.ndarray) -> bool:
        return bool(np.max(np.abs(np.roots(np.concatenate([[1.0], den[1:] + cv])))) < 1.0)

    def resid(cv: np.ndarray) -> np.ndarray:
        if not stable(cv):
            return np.full(y.shape[0], 1e3)
        return np.asarray(scipy.signal.lfilter(den, np.concatenate([[1.0], den[1:] + cv]), v))

    def normal(cv: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        e_f = scipy.signal.lfilter([1.0], np.concatenate([[1.0], den[1:] + cv]), e)
        jac = np.zeros((y.shape[0], n))
        for k in range(1, n + 1):
            jac[k:, k - 1] = -e_f[: y.shape[0] - k]
        return jac.T @ jac, jac.T @ e

    sol = levenberg_marquardt(resid, normal, np.zeros(n), max_nfev=40)
    if not np.any(sol.x) or 2.0 * sol.cost >= float(v @ v):
        return np.zeros((n, 1))
    return np.asarray(np.linalg.lstsq(m_mat, sol.x, rcond=None)[0]).reshape(n, 1)


def fit_delayed_observer_gain(
    a_mat: np.ndarray, b_mat: np.ndarray, c_mat: np.ndarray, d_mat: np.ndarray, nk: int, u: np.ndarray, y: np.ndarray
) -> np.ndarray:
    """Observer gain of :math:`q^{-n_k} G` in the state order ``[x; u(t-1); ..; u(t-n_k)]``.

    The shift-chain states are past inputs, known exactly, so their gain is zero and the
    gain of ``x`` is that of the delay-free model driven by ``u(t - n_k)``: ``n`` fitted
    parameters instead of ``n + n_k`` (a 37-sample delay at 1 kHz made the full fit take minutes).
    """
    u_shifted = np.concatenate([np.zeros(nk), u[: u.shape[0] - nk]]) if nk else u
    k_plant = fit_observer_gain(a_mat, b_mat, c_mat, d_mat, u_shifted, y)
    return np.vstack([k_plant, np.zeros((nk, 1))])


def discretise_zoh(a_c: np.ndarray, b_c: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation of (A, B) through the augmented matrix exponential."""
    n = a_c.shape[0]
    m = b_c.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = a_c
    aug[:n, n:] = b_c
    ex = scipy.linalg.expm(aug * dt_s)
    return ex[:n, :n], ex[:n, n:]


class LinearStepper:
    """One-sample-at-a-time runner of a discrete SISO state-space model.

    ``step(u_k)`` returns :math:`y_k = C x_k + D u_k` and advances
    :math:`x_{k+1} = A x_k + B u_k` (deviation units, model sample time).
    """

    def __init__(
        self, a_mat: np.ndarray, b_mat: np.ndarray, c_mat: np.ndarray, d_mat: np.ndarray, x0: np.ndarray | None = None
    ) -> None:
        self._a = np.array(a_mat, dtype=float)
        self._b = np.array(b_mat[:, 0], dtype=float)
        self._c = np.array(c_mat[0], dtype=float)
        self._d = float(d_mat[0, 0])
        n = self._a.shape[0]
        self._x = np.zeros(n) if x0 is None else np.array(x0, dtype=float)

    @property
    def state(self) -> np.ndarray:
        """Copy of the current state vector, shape (n,)."""
        return self._x.copy()

    def step(self, u_k: float) -> float:
        """Advance one sample with input ``u_k``; return the output at this sample."""
        y_k = float(self._c @ self._x) + self._d * u_k
        self._x = self._a @ self._x + self._b * u_k
        return y_k
