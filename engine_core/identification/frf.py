"""Empirical frequency response: Welch spectral estimate with coherence (no model)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal

#: The excited band is where the input's spectral density exceeds this fraction of its peak.
EXCITED_FRACTION = 0.01


@dataclass(frozen=True)
class EmpiricalFrf:
    """``H(f) = P_yu / P_uu`` (H1 estimator) and the coherence ``|P_yu|^2 / (P_uu P_yy)``.

    Attributes
    ----------
    frequency_hz, magnitude_db, phase_deg, coherence : tuple of float
        One value per frequency bin above 0 Hz.
    excited_band_hz : tuple of float
        Lowest and highest frequency where the input carries power (see :data:`EXCITED_FRACTION`).
    """

    frequency_hz: tuple[float, ...]
    magnitude_db: tuple[float, ...]
    phase_deg: tuple[float, ...]
    coherence: tuple[float, ...]
    excited_band_hz: tuple[float, float]

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form (lists of floats)."""
        return {
            "frequency_hz": list(self.frequency_hz),
            "magnitude_db": list(self.magnitude_db),
            "phase_deg": list(self.phase_deg),
            "coherence": list(self.coherence),
            "excited_band_hz": list(self.excited_band_hz),
        }


def empirical_frf(u: np.ndarray, y: np.ndarray, dt_s: float, *, n_segments: int = 16) -> EmpiricalFrf:
    """H1 estimate of the frequency response from input ``u`` to output ``y``.

    Parameters
    ----------
    u, y : ndarray, shape (n_samples,)
        Input and output deviations at sample time ``dt_s`` [s].
    n_segments : int
        Welch averages (Hann windows, 50 % overlap): more segments, lower variance, coarser
        resolution ``(n_segments / 2) / T``.

    Notes
    -----
    With noise only on the output the H1 estimator is unbiased; the coherence shows where
    the output is explained linearly by the input (1) and where noise or nonlinearity dominate.
    """
    fs = 1.0 / dt_s
    nperseg = max(16, int(2 * u.size // (n_segments + 1)))
    f, puu = scipy.signal.welch(u, fs=fs, nperseg=nperseg)
    _, pyu = scipy.signal.csd(u, y, fs=fs, nperseg=nperseg)
    _, coh = scipy.signal.coherence(u, y, fs=fs, nperseg=nperseg)
    keep = f > 0
    f, puu, pyu, coh = f[keep], puu[keep], pyu[keep], coh[keep]
    h = pyu / np.maximum(puu, 1e-300)
    excited = np.flatnonzero(puu >= EXCITED_FRACTION * np.max(puu))
    band = (float(f[excited[0]]), float(f[excited[-1]])) if excited.size else (float(f[0]), float(f[-1]))
    return EmpiricalFrf(
        frequency_hz=tuple(f.tolist()),
        magnitude_db=tuple((20.0 * np.log10(np.maximum(np.abs(h), 1e-300))).tolist()),
        phase_deg=tuple(np.degrees(np.unwrap(np.angle(h))).tolist()),
        coherence=tuple(np.clip(coh, 0.0, 1.0).tolist()),
        excited_band_hz=band,
    )
