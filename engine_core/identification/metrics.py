"""Goodness-of-fit metrics, residual tests and the fit report.

Notes
-----
With :math:`y` the measured and :math:`\\hat y` the model output (free-run simulation
unless stated otherwise),

.. math::

    \\mathrm{NRMSE} = \\frac{\\lVert y - \\hat y\\rVert_2}{\\lVert y - \\bar y\\rVert_2},
    \\qquad \\mathrm{fit} = 100\\,(1 - \\mathrm{NRMSE})\\ \\%,
    \\qquad \\mathrm{RMSE} = \\sqrt{\\tfrac1N \\textstyle\\sum (y - \\hat y)^2},

which is MATLAB's ``compare``/``goodnessOfFit('NRMSE')`` fit and the paper's Eq. (21).
Residual correlations are normalised so that lag 0 of the autocorrelation is 1; for white
residuals independent of the input, lags 1.. (auto) and 0.. (cross) lie within the 99 %
band :math:`\\pm 2.576/\\sqrt{N}` with probability 0.99 each.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from engine_core.errors import SignalShapeError

#: Largest lag of the residual correlation tests.
MAX_LAG = 25

#: Two-sided 99 % quantile of the standard normal distribution.
Z_99 = 2.576


def _pair(y: Any, y_hat: Any) -> tuple[np.ndarray, np.ndarray]:
    y_arr = np.asarray(y, dtype=float).reshape(-1)
    yh_arr = np.asarray(y_hat, dtype=float).reshape(-1)
    if y_arr.shape != yh_arr.shape:
        raise SignalShapeError(f"y and y_hat must have the same length: got {y_arr.shape[0]} and {yh_arr.shape[0]}")
    if y_arr.shape[0] == 0:
        raise SignalShapeError("y is empty: expected at least 1 sample, got 0")
    return y_arr, yh_arr


def nrmse(y: Any, y_hat: Any) -> float:
    """Normalised root-mean-square error :math:`\\lVert y-\\hat y\\rVert/\\lVert y-\\bar y\\rVert`.

    Parameters
    ----------
    y, y_hat : array_like, shape (n_samples,)
        Measured and model output, same unit.

    Returns
    -------
    float
        Dimensionless; 0 is a perfect fit, 1 is as good as the mean. ``inf`` when ``y`` is
        constant and ``y_hat`` differs from it, 0 when both are equal.
    """
    y_arr, yh_arr = _pair(y, y_hat)
    num = float(np.linalg.norm(y_arr - yh_arr))
    den = float(np.linalg.norm(y_arr - np.mean(y_arr)))
    if den == 0.0:
        return 0.0 if num == 0.0 else float("inf")
    return num / den


def fit_percent(y: Any, y_hat: Any) -> float:
    """MATLAB fit: :math:`100\\,(1 - \\lVert y-\\hat y\\rVert/\\lVert y-\\bar y\\rVert)`, %.

    Parameters
    ----------
    y, y_hat : array_like, shape (n_samples,)
        Measured and model output (free-run simulation for a simulation fit).

    Returns
    -------
    float
        100 for a perfect fit, 0 for the mean, negative (down to ``-inf``) for worse.
    """
    return 100.0 * (1.0 - nrmse(y, y_hat))


def rmse(y: Any, y_hat: Any) -> float:
    """Root-mean-square error (paper Eq. 21), in the unit of ``y``."""
    y_arr, yh_arr = _pair(y, y_hat)
    return float(np.sqrt(np.mean((y_arr - yh_arr) ** 2)))


def _xcorr(a: np.ndarray, b: np.ndarray, max_lag: int) -> np.ndarray:
    """``r[k] = sum_t a[t] b[t+k] / (N sigma_a sigma_b)`` for k = 0..max_lag."""
    a = a - np.mean(a)
    b = b - np.mean(b)
    n = a.shape[0]
    den = n * float(np.std(a)) * float(np.std(b))
    lags = min(max_lag, n - 1)
    r = np.zeros(max_lag + 1)
    if den == 0.0:
        return r
    for k in range(lags + 1):
        r[k] = float(np.dot(a[: n - k], b[k:])) / den
    return r


def residual_autocorrelation(e: Any, max_lag: int = MAX_LAG) -> np.ndarray:
    """Normalised autocorrelation of residuals ``e`` at lags 0..max_lag, shape (max_lag+1,)."""
    e_arr = np.asarray(e, dtype=float).reshape(-1)
    return _xcorr(e_arr, e_arr, max_lag)


def input_residual_crosscorrelation(u: Any, e: Any, max_lag: int = MAX_LAG) -> np.ndarray:
    """Normalised cross-correlation :math:`r_{ue}(k)` (input leads residual by k samples).

    Returns shape (max_lag+1,) for lags 0..max_lag.
    """
    u_arr, e_arr = _pair(u, e)
    return _xcorr(u_arr, e_arr, max_lag)


def correlation_band(n_samples: int) -> float:
    """Half width of the 99 % confidence band of a normalised correlation, ``2.576/sqrt(N)``."""
    return Z_99 / float(np.sqrt(max(n_samples, 1)))


@dataclass(frozen=True)
class FitReport:
    """Diagnostics of one identification run.

    Attributes
    ----------
    fit_percent, nrmse, rmse : float
        Free-run simulation metrics on the (decimated) estimation data; RMSE in output units.
    fit_percent_validation, nrmse_validation, rmse_validation : float or None
        The same on validation data, ``None`` when none was given.
    residual_autocorrelation : tuple of float
        Lags 0..25 of the one-step-ahead prediction residuals on the estimation data.
    input_residual_crosscorrelation : tuple of float
        Lags 0..25 of the input-residual cross-correlation.
    correlation_band : float
        99 % band half width ``2.576/sqrt(N)``.
    residuals_white, residuals_uncorrelated_with_input : bool
        Whether auto lags 1..25 and cross lags 0..25 lie inside the band.
    n_samples : int
        Estimation samples after decimation.
    elapsed_s : float
        Wall-clock time of the whole identification, s.
    converged : bool
        The optimiser met its tolerance (True when no iterative step was run).
    diverged : bool
        A free-run simulation left the stability guard's range (output was clipped).
    warnings : tuple of str
        Human-readable notes (non-convergence, divergence, non-minimum phase, ...).
    singular_values : tuple of float or None
        Subspace singular values (state-space models only).
    order : int or None
        Model order (state dimension, number of poles).
    horizons : tuple of int or None
        Past and future block-Hankel horizons of the subspace step.
    input_delay : int or None
        Pure input delay of the model, samples at the model sample time (chosen or given).
    refinement_start : str or None
        SS models: which start won the simulation-error refinement (``subspace`` or ``arx``)
        and both final costs; None when not refined.
    rate_change : str or None
        Set when the model's sample rate differs from the record's (decimation), saying from
        what to what; None when the record's own rate was kept.
    """

    fit_percent: float = float("nan")
    nrmse: float = float("nan")
    rmse: float = float("nan")
    fit_percent_validation: float | None = None
    nrmse_validation: float | None = None
    rmse_validation: float | None = None
    residual_autocorrelation: tuple[float, ...] = ()
    input_residual_crosscorrelation: tuple[float, ...] = ()
    correlation_band: float = float("nan")
    residuals_white: bool = False
    residuals_uncorrelated_with_input: bool = False
    n_samples: int = 0
    elapsed_s: float = 0.0
    converged: bool = True
    diverged: bool = False
    warnings: tuple[str, ...] = field(default_factory=tuple)
    singular_values: tuple[float, ...] | None = None
    order: int | None = None
    horizons: tuple[int, int] | None = None
    input_delay: int | None = None
    rate_change: str | None = None
    refinement_start: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict (tuples become lists; floats are exact)."""
        d = asdict(self)
        for key, value in d.items():
            if isinstance(value, tuple):
                d[key] = list(value)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FitReport:
        """Inverse of :meth:`to_dict`."""
        kw = dict(d)
        for key in ("residual_autocorrelation", "input_residual_crosscorrelation", "warnings"):
            kw[key] = tuple(kw[key])
        for key in ("singular_values", "horizons"):
            if kw.get(key) is not None:
                kw[key] = tuple(kw[key])
        return cls(**kw)


def residual_fields(u: np.ndarray, e: np.ndarray) -> dict[str, Any]:
    """Residual-test fields of :class:`FitReport` for input ``u`` and residuals ``e``."""
    auto = residual_autocorrelation(e)
    cross = input_residual_crosscorrelation(u, e)
    band = correlation_band(e.shape[0])
    return {
        "residual_autocorrelation": tuple(float(v) for v in auto),
        "input_residual_crosscorrelation": tuple(float(v) for v in cross),
        "correlation_band": band,
        "residuals_white": bool(np.all(np.abs(auto[1:]) <= band)),
        "residuals_uncorrelated_with_input": bool(np.all(np.abs(cross) <= band)),
    }
