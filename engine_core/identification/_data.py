"""Input checks and anti-alias decimation shared by every estimator.

Signals enter as 1-D arrays or time-major ``(n_samples, 1)`` arrays; the estimators are
single-input single-output, so a second dimension other than 1 is rejected with a message
that quotes the expected and the actual shape.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal

from engine_core.errors import ConfigError, DataError, SignalShapeError

#: Default target rate of :func:`~engine_core.identification.identify`: None keeps the record's
#: own rate (decimation is asked for explicitly and reported in ``FitReport.rate_change``).
DEFAULT_DECIMATE_TO_HZ: float | None = None

#: Relative standard deviation below which a signal counts as constant.
_CONSTANT_RTOL = 1e-10


def as_channel(x: object, name: str) -> np.ndarray:
    """Return ``x`` as a finite float 1-D array, shape ``(n_samples,)``.

    Accepts shape ``(n_samples,)`` or ``(n_samples, 1)``.
    """
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 2 and arr.shape[1] == 1:
        arr = arr[:, 0]
    if arr.ndim != 1:
        raise SignalShapeError(
            f"{name}: expected shape (n_samples,) or (n_samples, 1) (single channel, time-major), got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        first = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise SignalShapeError(f"{name}: {bad} non-finite value(s) (NaN or inf), first at sample {first}")
    return arr


def check_pair(u: object, y: object, *, u_name: str = "u", y_name: str = "y") -> tuple[np.ndarray, np.ndarray]:
    """Check an input/output record: same length, finite, exciting input."""
    u_arr = as_channel(u, u_name)
    y_arr = as_channel(y, y_name)
    if u_arr.shape[0] != y_arr.shape[0]:
        raise SignalShapeError(
            f"{u_name} and {y_name} must have the same length: {u_name} has "
            f"{u_arr.shape[0]} samples, {y_name} has {y_arr.shape[0]}"
        )
    if u_arr.shape[0] < 2:
        raise DataError(f"{u_name}: at least 2 samples required, got {u_arr.shape[0]}")
    scale = max(float(np.max(np.abs(u_arr))), 1.0)
    if float(np.std(u_arr)) <= _CONSTANT_RTOL * scale:
        raise DataError(f"{u_name} is constant (std {float(np.std(u_arr)):.3g}): the input does not excite the system")
    return u_arr, y_arr


def check_dt(dt_s: object) -> float:
    """Return ``dt_s`` as a positive finite float or raise :class:`ConfigError`."""
    try:
        dt = float(dt_s)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise ConfigError("dt_s", f"must be a number, got {dt_s!r}") from exc
    if not np.isfinite(dt) or dt <= 0.0:
        raise ConfigError("dt_s", f"sample time must be positive and finite, got {dt!r} s")
    return dt


def check_min_samples(n_samples: int, n_required: int, what: str) -> None:
    """Raise :class:`DataError` when the record is too short for the model orders."""
    if n_samples < n_required:
        raise DataError(f"too few samples for {what}: need at least {n_required} (after decimation), got {n_samples}")


def decimation_factor(dt_s: float, decimate_to_hz: float | None) -> int:
    """Integer decimation factor bringing ``1/dt_s`` down to about ``decimate_to_hz``.

    The factor is ``floor(fs / decimate_to_hz)`` so the new rate is never below the target;
    ``None`` or a target at or above the original rate gives 1 (no decimation).
    """
    if decimate_to_hz is None:
        return 1
    target = float(decimate_to_hz)
    if not np.isfinite(target) or target <= 0.0:
        raise ConfigError("decimate_to_hz", f"must be positive or None, got {decimate_to_hz!r}")
    return max(int(np.floor((1.0 / dt_s) / target + 1e-9)), 1)


def decimate(x: np.ndarray, factor: int) -> np.ndarray:
    """Anti-alias filter and downsample by an integer factor.

    Parameters
    ----------
    x : ndarray, shape (n_samples,)
        Signal at the original rate.
    factor : int
        Decimation factor; 1 returns ``x`` unchanged.

    Returns
    -------
    ndarray, shape (ceil(n_samples / factor),)

    Notes
    -----
    A 6th-order Butterworth low pass at 0.8 times the new Nyquist frequency is applied
    forwards and backwards (``scipy.signal.sosfiltfilt``), so the filter adds no phase: as
    the same filter is applied to input and output, the input-output relation of a linear
    plant is unchanged in the retained band.
    """
    if factor == 1:
        return x
    sos = scipy.signal.butter(6, 0.8 / factor, output="sos")
    padlen = min(3 * (2 * sos.shape[0] + 1), x.shape[0] - 1)
    return np.ascontiguousarray(scipy.signal.sosfiltfilt(sos, x, padlen=padlen)[::factor])


@dataclass(frozen=True)
class Record:
    """A checked, decimated SISO record.

    Attributes
    ----------
    u, y : ndarray, shape (n_samples,)
        Input and output at the model sample time.
    dt_s : float
        Model sample time, s.
    factor : int
        Decimation factor that was applied.
    """

    u: np.ndarray
    y: np.ndarray
    dt_s: float
    factor: int


def prepare(u: object, y: object, dt_s: object, decimate_to_hz: float | None, *, suffix: str = "") -> Record:
    """Check a record and decimate it to the model sample time."""
    dt = check_dt(dt_s)
    u_arr, y_arr = check_pair(u, y, u_name="u" + suffix, y_name="y" + suffix)
    factor = decimation_factor(dt, decimate_to_hz)
    if factor > 1 and u_arr.shape[0] < 4 * factor:
        raise DataError(f"record of {u_arr.shape[0]} samples too short to decimate by {factor}")
    return Record(u=decimate(u_arr, factor), y=decimate(y_arr, factor), dt_s=dt * factor, factor=factor)
