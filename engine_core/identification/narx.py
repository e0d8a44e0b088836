"""Nonlinear ARX identification (paper Eq. 20) with wavelet, sigmoid or linear output maps.

Notes
-----
The model (paper Eq. 20) is

.. math::

    y(t) = F\\big(y(t-1), \\dots, y(t-n_a), u(t-n_k), u(t-n_k-1), \\dots, u(t-n_k-n_b)\\big),

with the input delay :math:`n_k = 0` by default, which is the paper's direct term :math:`u(t)`;
a plant with dead time (the engine's induction-to-power delay) is better served by
``nk > 0`` or ``nk="auto"`` (picked by a linear output-error fit over a grid of delays). With the regressors standardised,
:math:`z = (\\varphi - \\mu)/\\sigma`, the output map is

.. math::

    F = \\mu_y + \\sigma_y \\Big(L^T z + d + \\sum_{k=1}^{K} a_k\\, g_k(z)\\Big),

where for ``"wavelet"`` (MATLAB ``wavenet``-like radial Mexican hat)
:math:`g_k = (p - r_k^2)\\, e^{-r_k^2/2}`, :math:`r_k = \\delta_k \\lVert z - c_k\\rVert`,
p the number of regressors, and for ``"sigmoid"``
:math:`g_k = 1/(1 + e^{-(w_k^T z + \\beta_k)})`. Centres :math:`c_k` come from k-means on
the regressors, dilations from the cluster radii; sigmoid directions are random (seeded)
and scaled to the data. The output weights :math:`(L, d, a)` are a ridge regression solved
through the Cholesky factor of the normal equations. The number of units (``n_units=None``)
is chosen by free-run fit on the last quarter of the estimation record. With
``focus="simulation"`` (default) a linear output-error model of the same orders is fitted
first, its free-run output replaces the measured outputs in the regressors (simulation
regressors, so the ridge step already approximates the simulation-error fit and is not
biased by output noise), and the output weights are then refined on the free-run
simulation error.

Free run starts from rest (zero past inputs and outputs, as the other models) unless past
outputs are given, and feeds the model's own outputs back; a stability guard bounds the output to the
training range widened by ``guard`` spans and flags divergence instead of returning NaN.

References
----------
Ozkan and Erbatur (2026), Appl. Sci. 16, 4037, Eq. (20).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numba
import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.signal

from engine_core.errors import ConfigError
from engine_core.identification import _oe
from engine_core.identification._data import check_min_samples
from engine_core.identification.base import (
    MODEL_CLASSES,
    IdentifiedModel,
    check_horizon,
    freeze,
    input_array,
    prediction_pair,
)
from engine_core.identification.metrics import FitReport, fit_percent

Nonlinearity = Literal["wavelet", "sigmoid", "linear"]
_KIND = {"linear": 0, "wavelet": 1, "sigmoid": 2}

#: Candidate unit counts for ``n_units=None``.
#: Unit counts tried when ``n_units`` is None; 0 is the linear model (the NARX's own linear start).
AUTO_UNITS = (0, 2, 4, 8, 16, 32)


@numba.njit(cache=True)
def _unit_sum(
    kind: int, z: np.ndarray, centres: np.ndarray, dil: np.ndarray, dirs: np.ndarray, weights: np.ndarray
) -> float:  # pragma: no cover - compiled
    total = 0.0
    p = z.shape[0]
    for k in range(weights.shape[0]):
        if kind == 1:
            r2 = 0.0
            for j in range(p):
                dz = (z[j] - centres[k, j]) * dil[k]
                r2 += dz * dz
            total += weights[k] * (p - r2) * np.exp(-0.5 * r2)
        else:
            s = dil[k]
            for j in range(p):
                s += dirs[k, j] * z[j]
            total += weights[k] / (1.0 + np.exp(-s))
    return total


@numba.njit(cache=True)
def _free_run(
    kind: int,
    na: int,
    nb: int,
    nk: int,
    u: np.ndarray,
    y_past: np.ndarray,
    u_past: np.ndarray,
    mu: np.ndarray,
    sig: np.ndarray,
    lin: np.ndarray,
    bias: float,
    centres: np.ndarray,
    dil: np.ndarray,
    dirs: np.ndarray,
    weights: np.ndarray,
    lo: float,
    hi: float,
) -> tuple[np.ndarray, bool]:  # pragma: no cover - compiled
    n = u.shape[0]
    p = na + nb + 1
    y = np.empty(n)
    yb = y_past.copy()  # yb[0] = y(t-1)
    ub = np.zeros(nk + nb + 1)  # in the loop ub[0] = u(t), ub[j] = u(t-j)
    ub[: nk + nb] = u_past  # u_past[0] = u(-1); the shift below moves it to ub[1]
    z = np.empty(p)
    diverged = False
    for t in range(n):
        for j in range(nk + nb, 0, -1):
            ub[j] = ub[j - 1]
        ub[0] = u[t]
        for j in range(na):
            z[j] = (yb[j] - mu[j]) / sig[j]
        for j in range(nb + 1):
            z[na + j] = (ub[nk + j] - mu[na + j]) / sig[na + j]
        acc = bias
        for j in range(p):
            acc += lin[j] * z[j]
        if kind != 0:
            acc += _unit_sum(kind, z, centres, dil, dirs, weights)
        yt = mu[p] + sig[p] * acc
        if not (yt >= lo and yt <= hi):
            diverged = True
            yt = min(max(yt, lo), hi) if yt == yt else mu[p]
        y[t] = yt
        for j in range(na - 1, 0, -1):
            yb[j] = yb[j - 1]
        if na > 0:
            yb[0] = yt
    return y, diverged


@numba.njit(cache=True)
def _free_run_jacobian(
    kind: int,
    na: int,
    nb: int,
    nk: int,
    u: np.ndarray,
    mu: np.ndarray,
    sig: np.ndarray,
    lin: np.ndarray,
    bias: float,
    centres: np.ndarray,
    dil: np.ndarray,
    dirs: np.ndarray,
    weights: np.ndarray,
    lo: float,
    hi: float,
) -> tuple[np.ndarray, bool, np.ndarray]:  # pragma: no cover - compiled
    """Free run from rest and its exact Jacobian over ``[lin, bias, weights]`` (forward sensitivities)."""
    n = u.shape[0]
    p = na + nb + 1
    n_units = weights.shape[0]
    n_par = p + 1 + n_units
    y = np.empty(n)
    jac = np.empty((n, n_par))
    yb = np.zeros(max(na, 1))  # yb[0] = y(t-1)
    sb = np.zeros((max(na, 1), n_par))  # sb[j] = d y(t-1-j) / d theta
    ub = np.zeros(nk + nb + 1)
    z = np.empty(p)
    dfdz = np.empty(max(na, 1))  # d F / d z_j of the output lags
    diverged = False
    for t in range(n):
        for j in range(nk + nb, 0, -1):
            ub[j] = ub[j - 1]
        ub[0] = u[t]
        for j in range(na):
            z[j] = (yb[j] - mu[j]) / sig[j]
        for j in range(nb + 1):
            z[na + j] = (ub[nk + j] - mu[na + j]) / sig[na + j]
        acc = bias
        row = jac[t]
        for j in range(p):
            acc += lin[j] * z[j]
            row[j] = z[j]
        row[p] = 1.0
        for j in range(na):
            dfdz[j] = lin[j]
        for k in range(n_units):
            if kind == 1:
                r2 = 0.0
                for j in range(p):
                    dz = (z[j] - centres[k, j]) * dil[k]
                    r2 += dz * dz
                e = np.exp(-0.5 * r2)
                g = (p - r2) * e
                dg_dr2 = -e - 0.5 * g
                for j in range(na):
                    dfdz[j] += weights[k] * dg_dr2 * 2.0 * dil[k] * dil[k] * (z[j] - centres[k, j])
            else:
                sk = dil[k]
                for j in range(p):
                    sk += dirs[k, j] * z[j]
                g = 1.0 / (1.0 + np.exp(-sk))
                for j in range(na):
                    dfdz[j] += weights[k] * g * (1.0 - g) * dirs[k, j]
            acc += weights[k] * g
            row[p + 1 + k] = g
        yt = mu[p] + sig[p] * acc
        clamped = not (yt >= lo and yt <= hi)
        if clamped:
            diverged = True
            yt = min(max(yt, lo), hi) if yt == yt else mu[p]
            for i in range(n_par):
                row[i] = 0.0  # a bounded output does not move with the parameters
        else:
            for i in range(n_par):
                v = row[i]
                for j in range(na):
                    v += dfdz[j] / sig[j] * sb[j, i]
                row[i] = sig[p] * v
        y[t] = yt
        for j in range(na - 1, 0, -1):
            yb[j] = yb[j - 1]
            sb[j] = sb[j - 1]
        if na > 0:
            yb[0] = yt
            sb[0] = row
    return y, diverged, jac


def regressors(u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int = 0) -> np.ndarray:
    """Regressor rows :math:`[y(t-1..t-n_a), u(t-n_k..t-n_k-n_b)]` for t >= max(na, nk + nb)."""
    start = max(na, nk + nb)
    n = u.shape[0]
    cols = [y[start - k : n - k] for k in range(1, na + 1)]
    cols += [u[start - k : n - k] for k in range(nk, nk + nb + 1)]
    return np.column_stack(cols)


@dataclass(frozen=True, eq=False, kw_only=True)
class NarxModel(IdentifiedModel):
    """Nonlinear ARX model (paper Eq. 20).

    Attributes
    ----------
    na, nb : int
        Output lags 1..na and input lags nk..nk+nb.
    nk : int
        Input delay, samples (0: the paper's direct term u(t)).
    nonlinearity : {"wavelet", "sigmoid", "linear"}
    mu, sigma : ndarray, shape (na + nb + 2,)
        Regressor standardisation; the last entries are the output mean and scale.
    lin : ndarray, shape (na + nb + 1,)
        Linear weights; ``bias`` the offset.
    centres : ndarray, shape (K, na + nb + 1)
        Wavelet centres (zeros for sigmoid).
    dilation : ndarray, shape (K,)
        Wavelet dilations or sigmoid offsets :math:`\\beta_k`.
    directions : ndarray, shape (K, na + nb + 1)
        Sigmoid directions (zeros for wavelet).
    weights : ndarray, shape (K,)
        Unit output weights.
    y_bounds : ndarray, shape (2,)
        Stability-guard output range, output units.
    """

    method = "narx"

    na: int
    nb: int
    nonlinearity: str
    mu: np.ndarray
    sigma: np.ndarray
    lin: np.ndarray
    bias: float
    centres: np.ndarray
    dilation: np.ndarray
    directions: np.ndarray
    weights: np.ndarray
    y_bounds: np.ndarray = field(default_factory=lambda: freeze([-np.inf, np.inf]))
    nk: int = 0

    def evaluate(self, phi: np.ndarray) -> np.ndarray:
        """Output map F on regressor rows ``phi`` (shape (n, na + nb + 1)), shape (n,)."""
        p = self.lin.size
        z = (phi - self.mu[:p]) / self.sigma[:p]
        acc = z @ self.lin + self.bias
        if self.weights.size:
            kind = _KIND[self.nonlinearity]
            for lo in range(0, z.shape[0], ROW_BLOCK):
                block = z[lo : lo + ROW_BLOCK]
                acc[lo : lo + ROW_BLOCK] += _units(kind, block, self.centres, self.dilation, self.directions) @ self.weights
        return np.asarray(self.mu[p] + self.sigma[p] * acc)

    def _past(self, y_init: float | np.ndarray | None) -> np.ndarray:
        if y_init is None:
            return np.zeros(self.na)
        past = np.atleast_1d(np.asarray(y_init, dtype=float))
        if past.size == 1:
            return np.full(self.na, float(past[0]))
        if past.size < self.na:
            raise ConfigError("y_init", f"expected a scalar or at least na={self.na} past outputs, got {past.size}")
        return np.ascontiguousarray(past[::-1][: self.na])

    def simulate_status(self, u: Any, *, y_init: float | np.ndarray | None = None) -> tuple[np.ndarray, bool]:
        """Free run and divergence flag (True when the guard bounded the output)."""
        u_arr = input_array(u)
        u_hold = 0.0 if y_init is None else float(u_arr[0])
        return self._run(u_arr, self._past(y_init), np.full(self.nk + self.nb, u_hold))

    def _run(self, u: np.ndarray, y_past: np.ndarray, u_past: np.ndarray) -> tuple[np.ndarray, bool]:
        """Free run from past outputs ``y_past`` and inputs ``u_past`` (both most recent first)."""
        y, diverged = _free_run(
            _KIND[self.nonlinearity],
            self.na,
            self.nb,
            self.nk,
            u,
            y_past,
            u_past,
            self.mu,
            self.sigma,
            self.lin,
            float(self.bias),
            self.centres,
            self.dilation,
            self.directions,
            self.weights,
            float(self.y_bounds[0]),
            float(self.y_bounds[1]),
        )
        return y, bool(diverged)

    def simulate(self, u: Any, *, y_init: float | np.ndarray | None = None) -> np.ndarray:
        """Free-run simulation.

        Parameters
        ----------
        u : array_like, shape (n_samples,)
            Input deviation at the model sample time.
        y_init : float or array_like, optional
            Past outputs (most recent last; a scalar is held), with the inputs before t = 0
            held at ``u[0]``. None starts from rest: zero past outputs and inputs (as the
            linear models).

        Returns
        -------
        ndarray, shape (n_samples,)
            Output deviation, bounded by the stability guard (see :meth:`simulate_status`).
        """
        return self.simulate_status(u, y_init=y_init)[0]

    def predict(self, u: Any, y: Any, horizon: int) -> np.ndarray:
        """k-step-ahead prediction: the model is iterated k times from measured outputs.

        Samples ``t < max(na, nk + nb) + k - 1`` repeat the measured output.
        """
        u_arr, y_arr = prediction_pair(u, y)
        k = check_horizon(horizon)
        start = max(self.na, self.nk + self.nb)
        n = u_arr.shape[0]
        # preds[j][t] = prediction of y(t) from outputs measured up to t - j.
        preds = [y_arr]
        for j in range(1, k + 1):
            yj = y_arr.copy()
            lagged = np.column_stack(
                [preds[max(j - i, 0)][start - i : n - i] for i in range(1, self.na + 1)]
                + [u_arr[start - i : n - i] for i in range(self.nk, self.nk + self.nb + 1)]
            )
            yj[start:] = np.clip(self.evaluate(lagged), self.y_bounds[0], self.y_bounds[1])
            preds.append(yj)
        return preds[k]

    def make_stepper(self, y_init: float | np.ndarray | None = None) -> NarxStepper:
        """Stepper as :meth:`simulate`: from rest, or past outputs ``y_init`` with the inputs held at the first input."""
        return NarxStepper(self, self._past(y_init), hold_first_input=y_init is not None)

    def _params_to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "na": self.na,
            "nb": self.nb,
            "nk": self.nk,
            "nonlinearity": self.nonlinearity,
            "bias": float(self.bias),
        }
        for name in ("mu", "sigma", "lin", "centres", "dilation", "directions", "weights", "y_bounds"):
            out[name] = getattr(self, name).tolist()
        out["n_units"] = int(self.weights.size)
        return out

    @classmethod
    def _params_from_dict(cls, d: Mapping[str, Any]) -> dict[str, Any]:
        p = int(d["na"]) + int(d["nb"]) + 1
        k = int(d["n_units"])
        kw: dict[str, Any] = {
            "na": int(d["na"]),
            "nb": int(d["nb"]),
            "nk": int(d.get("nk", 0)),
            "nonlinearity": str(d["nonlinearity"]),
            "bias": float(d["bias"]),
        }
        for name in ("mu", "sigma", "lin", "dilation", "weights", "y_bounds"):
            kw[name] = freeze(d[name])
        kw["centres"] = freeze(np.reshape(d["centres"], (k, p)))
        kw["directions"] = freeze(np.reshape(d["directions"], (k, p)))
        return kw


MODEL_CLASSES["narx"] = NarxModel


class NarxStepper:
    """Sample-by-sample NARX runner; ``step(u_k)`` uses u(k - nk) .. u(k - nk - nb)."""

    def __init__(self, model: NarxModel, y_past: np.ndarray, *, hold_first_input: bool = False) -> None:
        self._model = model
        self._y = list(np.asarray(y_past, dtype=float))  # [y(k-1), ..., y(k-na)]
        # [u(k-1), ..., u(k-nk-nb)]: zero from rest, or held at the first input.
        self._u: list[float] | None = None if hold_first_input else [0.0] * (model.nk + model.nb)

    def step(self, u_k: float) -> float:
        """Advance one sample with input ``u_k``; return y(k)."""
        m = self._model
        if self._u is None:
            self._u = [float(u_k)] * (m.nk + m.nb)
        u_all = [float(u_k), *self._u]
        phi = np.array([[*self._y, *u_all[m.nk :]]])
        y_k = float(np.clip(m.evaluate(phi)[0], m.y_bounds[0], m.y_bounds[1]))
        if m.na:
            self._y = [y_k, *self._y[:-1]]
        if self._u:
            self._u = u_all[:-1]
        return y_k


def _kmeans(z: np.ndarray, k: int, rng: np.random.Generator, iterations: int = 15) -> tuple[np.ndarray, np.ndarray]:
    """Lloyd's k-means (k-means++ start); returns centres (k, p) and RMS cluster radii (k,)."""
    sub = z[rng.choice(z.shape[0], size=min(z.shape[0], 3000), replace=False)]
    centres = [sub[rng.integers(sub.shape[0])]]
    for _ in range(1, k):
        d2 = np.min(np.sum((sub[:, None, :] - np.array(centres)[None]) ** 2, axis=2), axis=1)
        centres.append(sub[rng.choice(sub.shape[0], p=d2 / d2.sum()) if d2.sum() > 0 else rng.integers(sub.shape[0])])
    c = np.array(centres)
    for _ in range(iterations):
        label = np.argmin(np.sum((sub[:, None, :] - c[None]) ** 2, axis=2), axis=1)
        for j in range(k):
            members = sub[label == j]
            if members.shape[0]:
                c[j] = members.mean(axis=0)
    label = np.argmin(np.sum((sub[:, None, :] - c[None]) ** 2, axis=2), axis=1)
    radii = np.array(
        [np.sqrt(np.mean(np.sum((sub[label == j] - c[j]) ** 2, axis=1))) if np.any(label == j) else 1.0 for j in range(k)]
    )
    return c, np.maximum(radii, 1e-3)


#: Rows per block when unit features are formed (bounds memory at ROW_BLOCK x units).
ROW_BLOCK = 65_536


def _units(kind: int, z: np.ndarray, centres: np.ndarray, dil: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Unit outputs :math:`g_k(z)` for rows ``z`` (shape (n, p)), shape (n, K).

    The wavelet radius uses :math:`\\lVert z - c\\rVert^2 = \\lVert z\\rVert^2 - 2 z^T c +
    \\lVert c\\rVert^2`: an (n, K) product instead of an (n, K, p) difference array.
    """
    if kind == 1:
        d2 = np.sum(z * z, axis=1)[:, None] - 2.0 * (z @ centres.T) + np.sum(centres * centres, axis=1)[None, :]
        r2 = np.maximum(d2, 0.0) * (dil * dil)[None, :]
        return np.asarray((z.shape[1] - r2) * np.exp(-0.5 * r2))
    return np.asarray(1.0 / (1.0 + np.exp(-(z @ dirs.T + dil))))


def _ridge(gram: np.ndarray, rhs: np.ndarray, ridge: float) -> np.ndarray:
    """Ridge solution via Cholesky of :math:`F^T F + \\lambda I`.

    From the accumulated :math:`F^T F` and :math:`F^T t`, :math:`\\lambda` relative to the mean diagonal.
    """
    gram = gram.copy()
    lam = ridge * float(np.trace(gram)) / gram.shape[0]
    gram[np.diag_indices_from(gram)] += lam
    return np.asarray(scipy.linalg.cho_solve(scipy.linalg.cho_factor(gram), rhs))


def _build(
    u: np.ndarray,
    y: np.ndarray,
    dt_s: float,
    na: int,
    nb: int,
    nk: int,
    nonlinearity: str,
    n_units: int,
    ridge: float,
    seed: int,
    guard: float,
    start: tuple[np.ndarray, np.ndarray] | None = None,
) -> NarxModel:
    """Ridge fit with a fixed number of units.

    Without ``start`` all output weights are an equation-error ridge fit. With a linear
    output-error start ``(weights, y_sim)`` (raw weights on ``[y lags, u lags]`` and its
    free-run output), the linear part is that model, the output lags are its simulated
    outputs (simulation regressors) and only the units and bias are fitted, on the
    residual ``y - y_sim``: the start reproduces the linear output-error model exactly.
    """
    phi = regressors(u, y if start is None else start[1], na, nb, nk)
    target = y[max(na, nk + nb) :]
    y_sig = float(np.std(y)) or 1.0
    mu = np.concatenate([np.full(na, np.mean(y)), np.full(nb + 1, np.mean(u)), [np.mean(y)]])
    sig = np.concatenate([np.full(na, y_sig), np.full(nb + 1, np.std(u)), [y_sig]])
    p = phi.shape[1]
    z = (phi - mu[:p]) / sig[:p]
    rng = np.random.default_rng(seed)
    k = n_units if nonlinearity != "linear" else 0
    centres = np.zeros((k, p))
    dirs = np.zeros((k, p))
    dil = np.zeros(k)
    if nonlinearity == "wavelet" and k:
        centres, radii = _kmeans(z, k, rng)
        dil = 1.0 / radii
    elif nonlinearity == "sigmoid" and k:
        dirs = rng.standard_normal((k, p)) * (2.0 / np.sqrt(p))
        anchors = z[rng.choice(z.shape[0], size=k, replace=False)]
        dil = -np.sum(dirs * anchors, axis=1)  # each sigmoid centred on a data point
    # Normal equations accumulated over row blocks: the (n, p + 1 + K) feature matrix is never formed.
    width = k if start is not None else p + 1 + k
    gram = np.zeros((width, width))
    rhs = np.zeros(width)
    if start is None:
        t_all = (target - mu[p]) / sig[p]
    else:
        w_lin = start[0]
        t_all = (target - phi @ w_lin) / sig[p]
    for lo in range(0, z.shape[0], ROW_BLOCK):
        zb = z[lo : lo + ROW_BLOCK]
        units = _units(_KIND[nonlinearity], zb, centres, dil, dirs) if k else np.zeros((zb.shape[0], 0))
        feats = units if start is not None else np.hstack([zb, np.ones((zb.shape[0], 1)), units])
        gram += feats.T @ feats
        rhs += feats.T @ t_all[lo : lo + ROW_BLOCK]
    if start is None:
        theta = _ridge(gram, rhs, ridge)
    else:
        lin = w_lin * sig[:p] / sig[p]
        bias0 = (float(w_lin @ mu[:p]) - mu[p]) / sig[p]
        extra = _ridge(gram, rhs, ridge) if k else np.zeros(0)
        theta = np.concatenate([lin, [bias0], extra])
    span = float(np.ptp(y)) or 1.0
    bounds = np.array([float(np.min(y)) - guard * span, float(np.max(y)) + guard * span])
    return NarxModel(
        dt_s=dt_s,
        na=na,
        nb=nb,
        nonlinearity=nonlinearity,
        mu=freeze(mu),
        sigma=freeze(sig),
        lin=freeze(theta[:p]),
        bias=float(theta[p]),
        centres=freeze(centres),
        dilation=freeze(dil),
        directions=freeze(dirs),
        weights=freeze(theta[p + 1 :]),
        y_bounds=freeze(bounds),
        nk=nk,
    )


def _linear_start(u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int) -> tuple[np.ndarray, np.ndarray]:
    """Linear output-error model with the NARX orders (F: na, B: nb + 1 after nk).

    Returns its raw regressor weights ``[-f_1..-f_na, b_nk..b_nk+nb]`` and free-run output.
    """
    if na == 0:
        b = _oe.numerator_fit(u, y, np.ones(1), nb + 1, nk)
        f = np.ones(1)
    else:
        b0, f0 = _oe.arx_fit(u, y, na, nb + 1, nk)
        f0 = _oe.stabilised(f0)
        b0 = _oe.numerator_fit(u, y, f0, nb + 1, nk)
        res = _oe.refine_oe(u, y, b0, f0, delay=nk, fit_seed=False, max_nfev=50)
        b, f = res.b, res.f
    weights = np.concatenate([-f[1:], b[nk : nk + nb + 1]])
    return weights, _oe.oe_output(b, f, u, np.zeros(0))


def _refine_simulation(model: NarxModel, u: np.ndarray, y: np.ndarray, max_nfev: int) -> tuple[NarxModel, bool, str]:
    """Refine the output weights on the free-run simulation error.

    The Jacobian is exact: :func:`_free_run_jacobian` propagates the sensitivities
    :math:`S(t) = \\partial \\hat y(t)/\\partial\\theta` along the free run,
    :math:`S(t) = \\sigma_y\\big(\\partial F/\\partial\\theta + \\sum_j (\\partial F/\\partial z_j)
    S(t-j)/\\sigma_j\\big)` over the output lags j (zero where the guard bounds the output),
    one pass where finite differences cost one simulation per parameter.
    """
    p = model.lin.size
    scale = float(np.std(y)) or 1.0

    def with_theta(theta: np.ndarray) -> NarxModel:
        return dataclasses.replace(model, lin=freeze(theta[:p]), bias=float(theta[p]), weights=freeze(theta[p + 1 :]))

    def resid(theta: np.ndarray) -> np.ndarray:
        y_sim, diverged = with_theta(theta).simulate_status(u)
        return (y_sim - y) / scale * (10.0 if diverged else 1.0)

    def jac(theta: np.ndarray) -> np.ndarray:
        m = with_theta(theta)
        _, diverged, jac_mat = _free_run_jacobian(
            _KIND[m.nonlinearity],
            m.na,
            m.nb,
            m.nk,
            u,
            m.mu,
            m.sigma,
            m.lin,
            float(m.bias),
            m.centres,
            m.dilation,
            m.directions,
            m.weights,
            float(m.y_bounds[0]),
            float(m.y_bounds[1]),
        )
        jac_mat *= (10.0 if diverged else 1.0) / scale
        return np.asarray(jac_mat)

    theta0 = np.concatenate([model.lin, [model.bias], model.weights])
    sol = scipy.optimize.least_squares(resid, theta0, jac=jac, method="trf", max_nfev=max_nfev, x_scale="jac")
    if float(np.sum(sol.fun**2)) > float(np.sum(resid(theta0) ** 2)):
        return model, False, "simulation refinement did not improve the fit"
    return with_theta(sol.x), bool(sol.status > 0), str(sol.message)


def fit_narx(
    u: np.ndarray,
    y: np.ndarray,
    dt_s: float,
    *,
    na: int = 2,
    nb: int = 2,
    nk: int | str = 0,
    nonlinearity: Nonlinearity = "wavelet",
    n_units: int | None = None,
    ridge: float = 1e-6,
    focus: Literal["prediction", "simulation"] = "simulation",
    max_nfev: int = 30,
    seed: int = 0,
    guard: float = 2.0,
) -> tuple[dict[str, Any], FitReport]:
    """Nonlinear ARX fit (paper Eq. 20).

    Parameters
    ----------
    u, y : ndarray, shape (n_samples,)
        Input and output deviations at sample time ``dt_s``.
    dt_s : float
        Sample time, s.
    na, nb : int
        Output lags y(t-1..t-na) and input lags u(t-nk..t-nk-nb) (nb + 1 input regressors).
    nk : int or "auto"
        Input delay, samples. 0 (default) keeps the paper's direct term u(t) (Eq. 20);
        ``"auto"`` picks it by :func:`~engine_core.identification._oe.estimate_delay`
        (best free-run fit of a 2nd-order output-error model over 0..0.1 s). The bench
        experiment uses ``"auto"``.
    nonlinearity : {"wavelet", "sigmoid", "linear"}
        Output map; ``"linear"`` is plain ARX with a direct term.
    n_units : int or None
        Number of wavelet/sigmoid units; None picks from :data:`AUTO_UNITS` (0, the linear
        model, included) by free-run fit on the last quarter of the record, held out while
        the candidates are fitted on the first three quarters. The report warns if the
        final model simulates worse on the estimation data than its linear start.
    ridge : float
        Relative ridge weight :math:`\\lambda / (\\mathrm{tr}(F^TF)/p)` on the output weights.
    focus : {"prediction", "simulation"}
        ``"simulation"`` (default): ridge fit on simulation regressors of a linear
        output-error start, then the output weights refined on the free-run error;
        ``"prediction"`` keeps the equation-error (one-step) fit, faster but noise-biased.
    max_nfev : int
        Budget of the simulation refinement.
    seed : int
        Seed of the centre/direction initialisation.
    guard : float
        Stability guard: outputs are bounded to the training range widened by ``guard``
        times its span.

    Returns
    -------
    params : dict
        Keyword arguments of :class:`NarxModel`.
    report : FitReport
    """
    for name, value in (("na", na), ("nb", nb)):
        if isinstance(value, bool) or int(value) != value or value < 0:
            raise ConfigError(name, f"must be a non-negative integer, got {value!r}")
    if nonlinearity not in _KIND:
        raise ConfigError("nonlinearity", f"expected one of {sorted(_KIND)}, got {nonlinearity!r}")
    if focus not in ("prediction", "simulation"):
        raise ConfigError("focus", f"expected 'prediction' or 'simulation', got {focus!r}")
    if n_units is not None and (int(n_units) != n_units or n_units < 1):
        raise ConfigError("n_units", f"must be a positive integer or None, got {n_units!r}")
    p = na + nb + 1
    k_max = max(AUTO_UNITS) if n_units is None else int(n_units)
    delay = _oe.check_delay(nk)
    if delay is None:
        delay = _oe.estimate_delay(u, y, dt_s)
    check_min_samples(
        u.shape[0], max(na, delay + nb) + 10 * (p + 1 + k_max), f"NARX na={na}, nb={nb}, nk={delay} with {k_max} units"
    )
    warnings: list[str] = []
    start = _linear_start(u, y, na, nb, delay) if focus == "simulation" else None
    if nonlinearity == "linear":
        chosen = 0
    elif n_units is None:
        cut = (3 * u.shape[0]) // 4
        m_past = delay + nb
        scores = []
        for k in AUTO_UNITS:
            trial = _build(
                u[:cut],
                y[:cut],
                dt_s,
                na,
                nb,
                delay,
                nonlinearity,
                k,
                ridge,
                seed,
                guard,
                None if start is None else (start[0], start[1][:cut]),
            )
            # The held-out quarter starts from the measured past outputs and inputs.
            y_past = y[cut - na : cut][::-1].copy() if na else np.zeros(0)
            u_past = u[cut - m_past : cut][::-1].copy() if m_past else np.zeros(0)
            y_sim, diverged = trial._run(u[cut:], y_past, u_past)
            scores.append(-np.inf if diverged else fit_percent(y[cut:], y_sim))
        chosen = AUTO_UNITS[int(np.argmax(scores))]
        warnings.append(
            "units chosen on the held-out last quarter: "
            + ", ".join(f"{k}: {sc:.2f} %" for k, sc in zip(AUTO_UNITS, scores, strict=True))
            + f" -> {chosen}"
        )
    else:
        chosen = int(n_units)
    model = _build(u, y, dt_s, na, nb, delay, nonlinearity, chosen, ridge, seed, guard, start)
    converged = True
    if focus == "simulation":
        model, converged, message = _refine_simulation(model, u, y, max_nfev)
        if not converged:
            warnings.append(f"simulation-error refinement did not converge: {message}")
    if start is not None and chosen > 0:
        fit_start = fit_percent(y, start[1])
        y_final, _ = model._run(u, np.zeros(na), np.zeros(delay + nb))
        fit_final = fit_percent(y, y_final)
        if fit_final < fit_start:
            warnings.append(
                f"the {chosen}-unit model simulates worse on the estimation data ({fit_final:.2f} %) than its "
                f"linear start ({fit_start:.2f} %)"
            )
    params = {
        name: getattr(model, name)
        for name in (
            "na",
            "nb",
            "nk",
            "nonlinearity",
            "mu",
            "sigma",
            "lin",
            "bias",
            "centres",
            "dilation",
            "directions",
            "weights",
            "y_bounds",
        )
    }
    return params, FitReport(converged=converged, warnings=tuple(warnings), order=na, input_delay=delay)
