"""Excitation and profile signals sampled on a time grid.

All functions take ``time_s`` (1-D, seconds) and return a float64 array of the same
shape.  They are pure: the same arguments (and seed) give the same samples.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def constant(time_s: np.ndarray, value: float) -> np.ndarray:
    """A constant signal."""
    return np.full(time_s.shape, float(value))


def steps(time_s: np.ndarray, initial: float, steps_: Sequence[tuple[float, float]]) -> np.ndarray:
    """Piecewise-constant signal: ``initial``, then each ``(time_s, value)`` from its time on."""
    out = np.full(time_s.shape, float(initial))
    for t, v in sorted(steps_):
        out[time_s >= t] = v
    return out


def ramp(time_s: np.ndarray, start_value: float, end_value: float, start_s: float, end_s: float) -> np.ndarray:
    """Hold ``start_value``, ramp linearly over ``[start_s, end_s]``, then hold ``end_value``."""
    return np.interp(time_s, [start_s, end_s], [start_value, end_value])


def table(time_s: np.ndarray, points: Sequence[tuple[float, float]]) -> np.ndarray:
    """Linear interpolation through user ``(time_s, value)`` points, held beyond the ends."""
    pts = sorted(points)
    return np.interp(time_s, [p[0] for p in pts], [p[1] for p in pts])


def chirp(
    time_s: np.ndarray,
    amplitude: float,
    start_hz: float,
    end_hz: float,
    duration_s: float,
    start_s: float = 0.0,
) -> np.ndarray:
    """Linear chirp of the paper, zero outside ``[start_s, start_s + duration_s]``.

    Notes
    -----
    Eq. (18): ``u(t) = A cos(w1 t + (w2 - w1) t^2 / (2 N))`` for ``0 < t < N``, with
    ``w = 2 pi f`` and ``t`` counted from ``start_s``.
    """
    tau = time_s - start_s
    w1, w2 = 2.0 * np.pi * start_hz, 2.0 * np.pi * end_hz
    out = amplitude * np.cos(w1 * tau + (w2 - w1) * tau**2 / (2.0 * duration_s))
    out[(tau < 0.0) | (tau > duration_s)] = 0.0
    return out


def multisine(
    time_s: np.ndarray,
    amplitude: float,
    min_hz: float,
    max_hz: float,
    n_tones: int,
    seed: int,
    start_s: float = 0.0,
) -> np.ndarray:
    """Schroeder-phased multisine of ``n_tones`` log-spaced tones, peak scaled to ``amplitude``.

    Zero before ``start_s``.  The phases follow Schroeder's rule plus a seeded random
    offset, so different seeds give different realisations with the same spectrum.
    """
    freqs = np.geomspace(min_hz, max_hz, n_tones)
    k = np.arange(1, n_tones + 1)
    rng = np.random.default_rng(seed)
    phases = -np.pi * k * (k - 1) / n_tones + rng.uniform(0.0, 2.0 * np.pi)
    tau = np.maximum(time_s - start_s, 0.0)
    raw = np.zeros(tau.shape)
    for f, ph in zip(freqs, phases, strict=True):  # one tone at a time: memory stays O(samples)
        raw += np.sin(2.0 * np.pi * f * tau + ph)
    peak = float(np.max(np.abs(raw))) or 1.0
    out = amplitude * raw / peak
    out[time_s < start_s] = 0.0
    return out


def prbs(
    time_s: np.ndarray,
    amplitude: float,
    bit_time_s: float,
    seed: int,
    start_s: float = 0.0,
) -> np.ndarray:
    """Random binary sequence of ``±amplitude`` held for ``bit_time_s`` per bit, zero before ``start_s``."""
    tau = time_s - start_s
    n_bits = int(np.ceil(max(float(tau.max()), 0.0) / bit_time_s)) + 1
    bits = np.random.default_rng(seed).integers(0, 2, n_bits) * 2.0 - 1.0
    # a relative 1e-9 guard: sample times k*dt are not exact in binary, and without it a bit lasts
    # 49 or 51 samples wherever (k*dt) / bit_time_s lands just below an integer
    idx = np.clip(np.floor(tau / bit_time_s + 1e-9).astype(np.int64), 0, n_bits - 1)
    out = amplitude * bits[idx]
    out[tau < 0.0] = 0.0
    return out


def sine(time_s: np.ndarray, offset: float, amplitude: float, frequency_hz: float, start_s: float = 0.0) -> np.ndarray:
    """``offset + amplitude sin(2 pi f (t - start_s))`` after ``start_s``, ``offset`` before."""
    tau = time_s - start_s
    out = offset + amplitude * np.sin(2.0 * np.pi * frequency_hz * tau)
    out[tau < 0.0] = offset
    return out
