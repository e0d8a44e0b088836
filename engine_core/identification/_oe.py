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

so one Jacobian costs three ``lfilter`` calls, and the optimiser works on the p-by-p
normal equations (:mod:`~engine_core.identification._lm`), so a step's linear algebra does
not grow with the record.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft
import scipy.linalg
import scipy.signal

from engine_core.identification._lm import levenberg_marquardt


def shift(x: np.ndarray, k: int) -> np.ndarray:
    """Delay by ``k`` samples with zero fill, :math:`q^{-k} x`."""
    if k == 0:
        return x
    out = np.zeros_like(x)
    out[k:] = x[:-k]
    return out


def decay_length(f: np.ndarray, n_samples: int) -> int:
    """Samples after which the free response of ``1/f`` is below 1e-40 of its start (at most ``n_samples``).

    Filtering a decaying transient over a long record walks it through subnormal floats,
    which are ~100 times slower than normal ones (and so is every product with them); the
    transient is therefore computed over this many samples and is zero after.
    """
    if f.size <= 1:
        return min(1, n_samples)
    rho = float(np.max(np.abs(np.roots(f))))
    if rho >= 1.0 - 1e-12:
        return n_samples
    if rho < 1e-12:
        return min(f.size, n_samples)
    return min(n_samples, f.size + int(np.ceil(np.log(1e-40) / np.log(rho))))


def delayed_lfilter(b: np.ndarray, f: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``lfilter(b, f, x)`` along the last axis, the leading zeros of ``b`` applied as a shift.

    lfilter's cost grows with ``max(len(b), len(f))``: a 19-sample input delay written as
    leading zero taps made every pass of an order-2 model about 3 times dearer (measured
    10 ms against 34 ms per million samples).  The result is the same filter.
    """
    nonzero = np.flatnonzero(b)
    lead = int(nonzero[0]) if nonzero.size else b.size - 1
    if lead == 0:
        return np.asarray(scipy.signal.lfilter(b, f, x, axis=-1))
    out = np.zeros(x.shape, dtype=float)
    n = x.shape[-1]
    if lead < n:
        out[..., lead:] = scipy.signal.lfilter(b[lead:], f, x[..., : n - lead], axis=-1)
    return out


def oe_output(b: np.ndarray, f: np.ndarray, u: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """:math:`B/F\\,u + s/F`; ``f`` is the monic denominator [1, f_1, .., f_n]."""
    y = delayed_lfilter(b, f, u)
    if seed.size:
        m = decay_length(f, u.shape[0])
        s = np.zeros(m)
        s[: min(seed.size, m)] = seed[:m]
        y[:m] += scipy.signal.lfilter([1.0], f, s)
    return y


def lstsq_normal(phi: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Least squares ``phi @ theta ~ target`` through the column-scaled normal equations.

    ``phi`` has few columns and many rows: forming the p-by-p Gram matrix is one BLAS call and
    needs no copy of ``phi`` (an SVD-based ``lstsq`` of a million-row matrix costs ~10 times as
    much).  Columns are scaled to unit norm first, so the Gram matrix's condition is that of
    the regressors' correlations, and the small system is solved by an SVD (rank-safe).
    """
    norms = np.sqrt(np.einsum("ij,ij->j", phi, phi))
    norms = np.where(norms > 0.0, norms, 1.0)
    gram = (phi.T @ phi) / np.outer(norms, norms)
    rhs = (phi.T @ target) / norms
    return np.asarray(np.linalg.lstsq(gram, rhs, rcond=1e-13)[0] / norms)


def arx_fit(u: np.ndarray, y: np.ndarray, n_poles: int, n_b: int, delay: int) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares ARX :math:`F(q) y = B(q) u + e`.

    Returns ``b`` of length ``delay + n_b`` (first ``delay`` entries zero) and monic ``f`` of
    length ``n_poles + 1``.
    """
    start = max(n_poles, delay + n_b - 1)
    phi = np.empty((y.shape[0] - start, n_poles + n_b))
    for k in range(1, n_poles + 1):
        phi[:, k - 1] = -y[start - k : y.shape[0] - k]
    for j, k in enumerate(range(delay, delay + n_b)):
        phi[:, n_poles + j] = u[start - k : u.shape[0] - k]
    theta = lstsq_normal(phi, y[start:])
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
    phi = np.zeros((u.shape[0], n_b))
    for j, k in enumerate(range(delay, delay + n_b)):
        phi[k:, j] = u_f[: u.shape[0] - k]
    theta = lstsq_normal(phi, y)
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
    """True when all roots of the monic polynomial ``f`` lie inside the unit circle.

    Orders 1 and 2 use the Jury conditions (no root finding: this runs at every step).
    """
    if f.size <= 1:
        return True
    if f.size == 2:
        return bool(abs(f[1]) < 1.0)
    if f.size == 3:
        return bool(abs(f[2]) < 1.0 and abs(f[1]) < 1.0 + f[2])
    return bool(np.max(np.abs(np.roots(f))) < 1.0)


def refine_oe(
    u: np.ndarray, y: np.ndarray, b0: np.ndarray, f0: np.ndarray, *, delay: int = 0, fit_seed: bool = True, max_nfev: int = 100
) -> OEResult:
    """Minimise :math:`\\sum (y - \\hat y)^2` over B, F (and the seed) from (b0, f0).

    Entries ``b[:delay]`` stay zero. A step that makes F unstable is penalised, so the
    result is stable whenever ``f0`` is. ``max_nfev`` bounds the simulations (each costs one
    or two ``lfilter`` passes); a Jacobian costs three more and one p-by-p Gram matrix.
    """
    n = f0.size - 1
    nb = b0.size
    n_seed = n if fit_seed else 0
    scale = float(np.std(y)) or 1.0
    n_samples = y.shape[0]
    n_par = n + nb - delay + n_seed

    def unpack(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        f = np.concatenate([[1.0], theta[:n]])
        b = np.concatenate([np.zeros(delay), theta[n : n + nb - delay]])
        return b, f, theta[n + nb - delay :]

    def resid(theta: np.ndarray) -> np.ndarray:
        b, f, seed = unpack(theta)
        if not stable(f):
            return np.full(n_samples, 1e3)
        return (oe_output(b, f, u, seed) - y) / scale

    cols = np.zeros((n_samples, n_par), order="F")  # the Jacobian, one buffer for every step, columns contiguous

    def normal(theta: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        _, f, _ = unpack(theta)
        y_f = scipy.signal.lfilter([1.0], f, r * scale + y)  # r * scale + y is the model output
        u_f = scipy.signal.lfilter([1.0], f, u)
        for k in range(1, n + 1):
            cols[k:, k - 1] = -y_f[: n_samples - k]
        for j, k in enumerate(range(delay, nb)):
            cols[k:, n + j] = u_f[: n_samples - k]
        if n_seed:  # the seed's columns: the impulse response of 1/F, shifted
            m = decay_length(f, n_samples)
            impulse = np.zeros(m)
            impulse[0] = 1.0
            h = scipy.signal.lfilter([1.0], f, impulse)
            for k in range(n_seed):
                col = cols[:, n + nb - delay + k]
                col[:] = 0.0
                col[k : min(m + k, n_samples)] = h[: n_samples - k]
        return (cols.T @ cols) / scale**2, (cols.T @ r) / scale

    theta0 = np.concatenate([f0[1:], b0[delay:], np.zeros(n_seed)])
    if not stable(f0):
        return OEResult(b=b0, f=f0, seed=np.zeros(n_seed), converged=False, message="unstable start", n_evaluations=0)
    sol = levenberg_marquardt(resid, normal, theta0, max_nfev=max_nfev)
    b, f, seed = unpack(sol.x)
    return OEResult(b=b, f=f, seed=seed, converged=sol.converged and stable(f), message=sol.message, n_evaluations=sol.nfev)


#: Longest input delay searched by :func:`estimate_delay` when none is given, s.
MAX_AUTO_DELAY_S = 0.1
#: Relative simulation-error improvement a larger delay needs to win.
DELAY_COST_RTOL = 0.005
#: A leading B tap below this fraction of the largest counts as dead time.
NEGLIGIBLE_TAP = 0.05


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


#: Above this many candidate-delay samples ((max delay + 1) x record length) the delay fits
#: are made in the frequency domain (:func:`_spectral_costs`) instead of by simulation.
FULL_SCAN_SAMPLES = 2_000_000
#: Frequency bins kept by the spectral fits: those with the most input power.
SPECTRAL_BINS = 4096
#: Evaluation budget of each spectral fit (they are cheap: a few thousand bins, no recursion);
#: they stop at a relative cost change of 1e-7, far below the 0.5 % a delay needs to win.
SPECTRAL_NFEV = 40


@dataclass(frozen=True)
class _Spectra:
    """The kept rfft bins of a record: angular frequency (rad/sample), U, Y, Parseval weights."""

    w: np.ndarray
    u: np.ndarray
    y: np.ndarray
    weight: np.ndarray


def _spectra(u: np.ndarray, y: np.ndarray) -> _Spectra:
    n = u.shape[0]
    u_f = scipy.fft.rfft(u)
    y_f = scipy.fft.rfft(y)
    power = np.abs(u_f) ** 2
    keep = np.flatnonzero(power >= 1e-8 * float(np.max(power)))
    if keep.size > SPECTRAL_BINS:
        keep = np.sort(np.argpartition(power, -SPECTRAL_BINS)[-SPECTRAL_BINS:])
    edge = (keep == 0) | ((n % 2 == 0) & (keep == n // 2))
    weight = np.where(edge, 1.0, 2.0) / n  # sum_t x^2 = sum_k weight_k |X_k|^2 (Parseval, rfft)
    return _Spectra(w=2.0 * np.pi * keep / n, u=u_f[keep], y=y_f[keep], weight=weight)


def _spectral_costs(
    u: np.ndarray, y: np.ndarray, n: int, delays: range, start: np.ndarray
) -> tuple[list[tuple[float, np.ndarray]], np.ndarray]:
    """Output-error fit of order ``n`` (``n + 1`` taps) at each delay, in the frequency domain.

    By Parseval, :math:`\\lVert y - q^{-k} B/F\\,u \\rVert^2 = \\sum_\\omega w_\\omega
    |Y - e^{-j\\omega k} B/F\\, U|^2` for the circular convolution; on a long record the
    difference (the transients at its ends) is negligible, and the delay is an exact phase.
    Only the :data:`SPECTRAL_BINS` bins with the most input power are kept (the others add a
    constant), so each fit costs O(bins), not O(N).  Each delay starts from the previous
    delay's solution (``start``: ``[f_1..f_n, b_0..b_n]`` for the first).

    Returns
    -------
    fits : list of (cost, b)
        Per delay: the kept bins' squared error and ``b`` with ``k`` leading zeros.
    theta : ndarray
        The last delay's ``[f_1..f_n, b_0..b_n]`` (the start of a widened range).
    """
    sp = _spectra(u, y)
    sqrt_w = np.sqrt(sp.weight)
    z_f = np.exp(-1j * np.outer(np.arange(1, n + 1), sp.w))  # z^-1 .. z^-n, shape (n, bins)
    z_b = np.exp(-1j * np.outer(np.arange(0, n + 1), sp.w))  # z^0 .. z^-n
    out: list[tuple[float, np.ndarray]] = []
    theta = np.asarray(start, dtype=float)
    for k in delays:
        phase = np.exp(-1j * k * sp.w) * sp.u * sqrt_w

        def parts(th: np.ndarray, phase: np.ndarray = phase) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            den = 1.0 + th[:n] @ z_f
            num = th[n:] @ z_b
            return den, num, sp.y * sqrt_w - phase * num / den

        def resid(th: np.ndarray) -> np.ndarray:
            if not stable(np.concatenate([[1.0], th[:n]])):
                return np.full(2 * sp.w.size, 1e3 * float(np.max(np.abs(sp.y * sqrt_w))))
            e = parts(th)[2]
            return np.concatenate([e.real, e.imag])

        def normal(th: np.ndarray, _: np.ndarray, phase: np.ndarray = phase) -> tuple[np.ndarray, np.ndarray]:
            den, num, e = parts(th)
            g = phase / den
            jac = np.vstack([g * num / den * z_f, -g * z_b])  # d e / d theta, shape (p, bins)
            return np.real(np.conj(jac) @ jac.T), np.real(np.conj(jac) @ e)

        sol = levenberg_marquardt(resid, normal, theta, max_nfev=SPECTRAL_NFEV, ftol=1e-7, xtol=1e-8)
        theta = sol.x
        out.append((2.0 * sol.cost, np.concatenate([np.zeros(k), theta[n:]])))
    return out, theta


def estimate_delay(
    u: np.ndarray, y: np.ndarray, dt_s: float, *, n: int = 2, max_delay: int | None = None, spectral: bool | None = None
) -> int:
    """Input delay (samples): the best 2nd-order output-error fit, plus its negligible leading taps.

    Every delay 0..``max_delay`` (default :data:`MAX_AUTO_DELAY_S` / dt, widened while the
    choice sits at the top of the range, up to ``n_samples / 20``) is fitted
    (:func:`linear_oe`, ``n + 1`` B coefficients, a few iterations each) and scored by its
    free-run simulation error; a larger delay must lower the error by :data:`DELAY_COST_RTOL`
    to win.  A model with ``n + 1`` taps after ``k`` samples represents a plant whose first
    tap is at ``k .. k + n`` equally well (a first-order lag with dead time ``d`` fits exactly
    at ``k = d - 2 .. d``), so the winner's leading taps below :data:`NEGLIGIBLE_TAP` of its
    largest are dead time too and are added to the delay.  Cross-correlation is not used: with
    a low-pass plant its peak sits at the group delay, not at the dead time.

    On a long record (``spectral=None`` and more than :data:`FULL_SCAN_SAMPLES` candidate
    samples, or ``spectral=True``) the fits are made in the frequency domain
    (:func:`_spectral_costs`: the same output-error cost by Parseval, on the bins with the
    most input power, each delay started from the previous one's solution and fitted to
    convergence), so the search costs two FFTs plus O(bins) per delay instead of
    O(N) per simulation.
    """
    n_samples = u.shape[0]
    cap = max(0, n_samples // 20)
    top = max_delay if max_delay is not None else max(round(MAX_AUTO_DELAY_S / dt_s), 1)
    top = max(0, min(top, cap))
    if spectral is None:
        spectral = (top + 1) * n_samples > FULL_SCAN_SAMPLES
    fits: list[tuple[float, np.ndarray]] = []
    theta: np.ndarray | None = None
    while True:
        if spectral:
            if theta is None:  # the ARX start of linear_oe, at delay 0
                f0 = stabilised(arx_fit(u, y, n, n + 1, 0)[1])
                theta = np.concatenate([f0[1:], numerator_fit(u, y, f0, n + 1, 0)])
            more, theta = _spectral_costs(u, y, n, range(len(fits), top + 1), theta)
            fits += more
        else:
            for k in range(len(fits), top + 1):
                res = linear_oe(u, y, n, k, max_nfev=6)
                fits.append((float(np.sum((oe_output(res.b, res.f, u, np.zeros(0)) - y) ** 2)), np.asarray(res.b)))
        best_k, best_cost = 0, np.inf
        for k, (cost, _) in enumerate(fits):
            if cost < (1.0 - DELAY_COST_RTOL) * best_cost:
                best_k, best_cost = k, cost
        b = np.abs(fits[best_k][1][best_k:])  # the taps after the delay
        lead = 0
        while lead < b.size - 1 and b[lead] < NEGLIGIBLE_TAP * np.max(b):
            lead += 1
        chosen = best_k + lead
        # widen only while the choice sits at the top of a range the caller did not fix
        if max_delay is not None or chosen < top or top >= cap:
            return chosen
        top = min(2 * top, cap)
