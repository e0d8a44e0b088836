"""Known-truth input records shared by the identification tests (paper Eq. 18 chirp, PRBS)."""

from __future__ import annotations

import numpy as np


def chirp(duration_s: float, dt_s: float, f1_hz: float, f2_hz: float, amplitude: float = 1.0) -> np.ndarray:
    """Paper Eq. (18): u = A cos(w1 t + (w2 - w1) t^2 / (2 N))."""
    t = np.arange(round(duration_s / dt_s)) * dt_s
    w1, w2 = 2 * np.pi * f1_hz, 2 * np.pi * f2_hz
    return np.asarray(amplitude * np.cos(w1 * t + (w2 - w1) * t**2 / (2 * duration_s)))


def prbs(n_samples: int, hold: int, rng: np.random.Generator) -> np.ndarray:
    """Random binary sequence of +/-1 held for ``hold`` samples."""
    return np.repeat(rng.choice([-1.0, 1.0], size=n_samples // hold + 1), hold)[:n_samples]
