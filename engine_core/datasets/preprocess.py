"""A dataset to estimation and validation records, every step recorded.

The order of the steps and their meaning are documented on
:class:`~engine_core.datasets.spec.Preprocessing`.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import scipy.signal

from engine_core.datasets.mapping import ChannelMapping
from engine_core.datasets.spec import Preprocessing, TimeRange
from engine_core.errors import DatasetError

RPM_TO_RAD_S = np.pi / 30.0
#: Default split when no range is given: the first 70 % estimate, the last 30 % validate.
DEFAULT_ESTIMATION_FRACTION = 0.7
#: Warm-up before the validation range, as a fraction of its length (see :class:`Prepared`).
WARMUP_FRACTION = 0.2
#: Fewest samples of a range after preprocessing.
MIN_RANGE_SAMPLES = 20


@dataclass(frozen=True)
class Prepared:
    """Estimation and validation records ready for :func:`~engine_core.identification.identify`.

    Attributes
    ----------
    u, y, u_val, y_val : ndarray
        Deviations from (``u_offset``, ``y_offset``) at ``dt_s``.
    dt_s : float
        Model sample time, s (the native one unless resampled).
    native_dt_s : float
        The dataset's sample time, s.
    u_offset, y_offset : float
        Operating point removed (input and output units).
    steps : tuple of str
        One line per step, in order, for the report.
    rate_change : str or None
        Set when the model's rate differs from the dataset's.
    estimation_range, validation_range : TimeRange
        The ranges used [s].
    n_warmup : int
        Leading samples of ``u_val`` / ``y_val`` taken from just before the validation range
        (at the model rate): the free-run simulation starts there so that the unknown initial
        state is not scored (MATLAB's ``compare`` estimates it instead); fit % on the validation
        range skips them.
    """

    u: np.ndarray
    y: np.ndarray
    u_val: np.ndarray
    y_val: np.ndarray
    dt_s: float
    native_dt_s: float
    u_offset: float
    y_offset: float
    steps: tuple[str, ...]
    rate_change: str | None
    estimation_range: TimeRange
    validation_range: TimeRange
    n_warmup: int = 0


def reconstruct_eq17(speed_rpm: np.ndarray, dyno_torque_nm: np.ndarray, dt_s: float, mapping: ChannelMapping) -> np.ndarray:
    """Engine torque rebuilt from measured speed and dyno torque (paper Eq. 17), Nm.

    ``T_eng G_filter = G_filter (J s + B) w + G_filter T_dyno`` with ``w`` in rad/s and
    ``T_dyno`` the torque the dyno absorbs.  ``G_filter`` is a Butterworth low pass that
    makes the improper ``J s + B`` causal; both parts are Tustin-discretised at ``dt_s``
    and start in steady state.
    """
    p = mapping.bench
    if not p.filter_cutoff_hz < 0.25 / dt_s:
        raise DatasetError(
            "mapping.bench.filter_cutoff_hz",
            f"{p.filter_cutoff_hz:g} Hz must be below {0.25 / dt_s:g} Hz (a quarter of the sample rate)",
        )
    b, a = scipy.signal.butter(p.filter_order, 2.0 * np.pi * p.filter_cutoff_hz, analog=True)
    fs = 1.0 / dt_s
    bs, as_ = scipy.signal.bilinear(np.polymul(np.atleast_1d(b), [p.inertia_kgm2, p.friction_nms_per_rad]), a, fs=fs)
    bf, af = scipy.signal.bilinear(np.atleast_1d(b), a, fs=fs)
    w = np.asarray(speed_rpm, dtype=float) * RPM_TO_RAD_S
    shaft = scipy.signal.lfilter(bs, as_, w, zi=scipy.signal.lfilter_zi(bs, as_) * w[0])[0]
    dyno = scipy.signal.lfilter(bf, af, dyno_torque_nm, zi=scipy.signal.lfilter_zi(bf, af) * dyno_torque_nm[0])[0]
    return np.asarray(shaft + dyno)


def check_range(rng: TimeRange, time_s: np.ndarray, name: str) -> None:
    """Raise :class:`DatasetError` when ``rng`` reaches outside the record ``time_s``.

    A start may lie half a sample interval before the first sample, an end up to one interval
    after the last (the record's duration, n samples times the interval, which the Datasets
    page offers as its end); anything further is refused rather than silently clipped,
    naming the field (``preprocessing.<name>``), the bound and the record's span.
    """
    t_first, t_last = float(time_s[0]), float(time_s[-1])
    dt = float(time_s[1] - time_s[0]) if time_s.size > 1 else 0.0
    for bound, value in (("start_s", rng.start_s), ("end_s", rng.end_s)):
        if not t_first - 0.5 * dt <= value <= t_last + (dt if bound == "end_s" else 0.5 * dt):
            raise DatasetError(
                f"preprocessing.{name}",
                f"{bound} = {value:g} s is outside the record, which spans {t_first:g} to {t_last:g} s "
                f"(range [{rng.start_s:g}, {rng.end_s:g}] s)",
            )


def check_ranges(pre: Preprocessing, time_s: np.ndarray) -> None:
    """Check the estimation and validation ranges of ``pre`` against the record (see :func:`check_range`)."""
    for name in ("estimation_range", "validation_range"):
        rng = getattr(pre, name)
        if rng is not None:
            check_range(rng, time_s, name)


def _indices(time_s: np.ndarray, rng: TimeRange, name: str) -> slice:
    check_range(rng, time_s, name)
    lo = int(np.searchsorted(time_s, rng.start_s, side="left"))
    hi = int(np.searchsorted(time_s, rng.end_s, side="right"))
    if hi - lo < MIN_RANGE_SAMPLES:
        raise DatasetError(
            f"preprocessing.{name}",
            f"[{rng.start_s:g}, {rng.end_s:g}] s holds {max(hi - lo, 0)} samples; the record spans "
            f"{time_s[0]:g} to {time_s[-1]:g} s and a range needs at least {MIN_RANGE_SAMPLES}",
        )
    return slice(lo, hi)


def _linear_trend(x: np.ndarray) -> np.ndarray:
    k = np.arange(x.size, dtype=float)
    slope, intercept = np.polyfit(k, x, 1)
    return np.asarray(slope * k + intercept)


def _filter(x: np.ndarray, sos: np.ndarray) -> np.ndarray:
    padlen = min(3 * (2 * sos.shape[0] + 1), x.shape[0] - 1)
    return np.asarray(scipy.signal.sosfiltfilt(sos, x, padlen=padlen))


def prepare_dataset(time_s: np.ndarray, channels: dict[str, np.ndarray], mapping: ChannelMapping, pre: Preprocessing) -> Prepared:
    """Apply ``mapping`` and ``pre`` to a checked table (see :class:`Preprocessing`).

    Raises
    ------
    DatasetError
        A range outside the record or too short, a filter edge at or above Nyquist, a
        resampling rate that leaves too few samples; ``field`` names the setting.
    """
    mapping.check_against(["time_s", *channels])
    dt = float(np.median(np.diff(time_s)))
    fs = 1.0 / dt
    steps: list[str] = [f"dataset at {fs:.6g} Hz ({dt:.6g} s), {time_s.size} samples"]
    u_all = channels[mapping.input]
    if mapping.output_mode == "eq17":
        assert mapping.speed is not None and mapping.dyno_torque is not None
        y_all = reconstruct_eq17(channels[mapping.speed], channels[mapping.dyno_torque], dt, mapping)
        p = mapping.bench
        steps.append(
            f"output rebuilt by Eq. 17 from {mapping.speed} and {mapping.dyno_torque}: J = {p.inertia_kgm2:g} kg m^2, "
            f"B = {p.friction_nms_per_rad:g} N m s/rad, G_filter order {p.filter_order} at {p.filter_cutoff_hz:g} Hz"
        )
    else:
        assert mapping.output is not None
        y_all = channels[mapping.output]
    t_first, t_last = float(time_s[0]), float(time_s[-1])
    split = t_first + DEFAULT_ESTIMATION_FRACTION * (t_last - t_first)
    est_rng = pre.estimation_range or TimeRange(start_s=max(t_first, 0.0), end_s=split)
    val_rng = pre.validation_range or TimeRange(start_s=max(split, 0.0) + dt, end_s=max(t_last, dt))
    est, val = _indices(time_s, est_rng, "estimation_range"), _indices(time_s, val_rng, "validation_range")
    # warm-up: up to WARMUP_FRACTION of the validation range's length, from the samples before it
    n_warm = min(val.start, int(WARMUP_FRACTION * (val.stop - val.start)))
    val = slice(val.start - n_warm, val.stop)
    u, y, u_val, y_val = u_all[est], y_all[est], u_all[val], y_all[val]
    steps.append(
        f"estimation {est_rng.start_s:g}-{est_rng.end_s:g} s ({u.size} samples), "
        f"validation {val_rng.start_s:g}-{val_rng.end_s:g} s ({u_val.size - n_warm} samples, simulated from "
        f"{n_warm} samples earlier so the initial state is not scored)"
    )
    u0 = float(np.mean(u)) if pre.u_offset is None else pre.u_offset
    y0 = float(np.mean(y)) if pre.y_offset is None else pre.y_offset
    if pre.detrend == "none" and pre.u_offset is None and pre.y_offset is None:
        u0 = y0 = 0.0
    u, y, u_val, y_val = u - u0, y - y0, u_val - u0, y_val - y0
    steps.append(
        f"offsets removed: u {u0:.6g}, y {y0:.6g}"
        + (" (estimation means)" if pre.u_offset is None and pre.detrend != "none" else "")
    )
    if pre.detrend == "linear":
        u, y, u_val, y_val = (x - _linear_trend(x) for x in (u, y, u_val, y_val))
        steps.append("linear trends removed (each range its own least-squares line)")
    if pre.filter is not None:
        f = pre.filter
        nyq = 0.5 * fs
        if f.high_hz >= nyq:
            raise DatasetError("preprocessing.filter.high_hz", f"{f.high_hz:g} Hz must be below the Nyquist frequency {nyq:g} Hz")
        if f.type == "lowpass":
            sos = scipy.signal.butter(f.order, f.high_hz, btype="lowpass", fs=fs, output="sos")
            what = f"low pass at {f.high_hz:g} Hz"
        else:
            sos = scipy.signal.butter(f.order, [f.low_hz, f.high_hz], btype="bandpass", fs=fs, output="sos")
            what = f"band pass {f.low_hz:g}-{f.high_hz:g} Hz"
        u, y, u_val, y_val = (_filter(x, sos) for x in (u, y, u_val, y_val))
        steps.append(f"zero-phase Butterworth {what}, order {f.order}, on input and output")
    dt_model = dt
    rate_change: str | None = None
    if pre.resample_to_hz is not None and abs(pre.resample_to_hz - fs) > 1e-9 * fs:
        ratio = Fraction(pre.resample_to_hz / fs).limit_denominator(1000)
        if ratio <= 0:
            raise DatasetError("preprocessing.resample_to_hz", f"{pre.resample_to_hz:g} Hz is too far below the native {fs:g} Hz")
        up, down = ratio.numerator, ratio.denominator
        u, y, u_val, y_val = (np.asarray(scipy.signal.resample_poly(x, up, down, padtype="line")) for x in (u, y, u_val, y_val))
        dt_model = dt * down / up
        n_warm = round(n_warm * up / down)
        if min(u.size, u_val.size) < MIN_RANGE_SAMPLES:
            raise DatasetError(
                "preprocessing.resample_to_hz",
                f"{pre.resample_to_hz:g} Hz leaves fewer than {MIN_RANGE_SAMPLES} samples in a range",
            )
        rate_change = (
            f"rate changed from {fs:.6g} Hz to {1.0 / dt_model:.6g} Hz (x{up}/{down}, polyphase FIR with "
            "anti-alias low pass at the lower Nyquist frequency)"
        )
        steps.append(rate_change)
    else:
        steps.append(f"native rate kept: {fs:.6g} Hz")
    return Prepared(
        u=np.ascontiguousarray(u),
        y=np.ascontiguousarray(y),
        u_val=np.ascontiguousarray(u_val),
        y_val=np.ascontiguousarray(y_val),
        dt_s=dt_model,
        native_dt_s=dt,
        u_offset=u0,
        y_offset=y0,
        steps=tuple(steps),
        rate_change=rate_change,
        estimation_range=est_rng,
        validation_range=val_rng,
        n_warmup=n_warm,
    )
