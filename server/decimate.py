"""Min/max-per-bucket decimation of columnar signals, so peaks survive.

The samples are cut into equal buckets; each bucket yields two points.  Their times are
the bucket's first and last sample times, and each channel gets its bucket minimum and
maximum in the order they occur.  Every extreme value is therefore kept exactly; its time
is off by at most one bucket width.  All channels share one time vector (columnar JSON).
"""

from __future__ import annotations

import numpy as np


def minmax_decimate(t: np.ndarray, channels: dict[str, np.ndarray], max_points: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Decimate to at most ``max_points`` points (``max_points >= 2``); short input is returned as is."""
    n = len(t)
    if n <= max_points:
        return t, channels
    n_buckets = max(1, max_points // 2)
    edges = np.linspace(0, n, n_buckets + 1).astype(np.int64)
    starts, ends = edges[:-1], edges[1:] - 1
    keep = ends >= starts
    starts, ends = starts[keep], ends[keep]
    t_out = np.empty(2 * len(starts), dtype=np.float64)
    t_out[0::2], t_out[1::2] = t[starts], t[ends]
    out: dict[str, np.ndarray] = {}
    for name, v in channels.items():
        vmin = np.minimum.reduceat(v, starts)
        vmax = np.maximum.reduceat(v, starts)
        # which extreme comes first within each bucket decides the point order
        width = int(np.max(ends - starts + 1))
        if width <= 4096 and len(starts) * width <= 50_000_000:
            idx = starts[:, None] + np.arange(width)[None, :]
            valid = idx <= ends[:, None]
            idx = np.minimum(idx, n - 1)
            block = v[idx]
            argmin = np.argmin(np.where(valid, block, np.inf), axis=1)
            argmax = np.argmax(np.where(valid, block, -np.inf), axis=1)
            min_first = argmin <= argmax
        else:
            min_first = np.ones(len(starts), dtype=bool)
        col = np.empty(2 * len(starts), dtype=v.dtype)
        col[0::2] = np.where(min_first, vmin, vmax)
        col[1::2] = np.where(min_first, vmax, vmin)
        out[name] = col
    return t_out, out


def window(t: np.ndarray, t0: float | None, t1: float | None) -> slice:
    """Index slice of the samples with ``t0 <= t <= t1`` (``t`` sorted)."""
    lo = 0 if t0 is None else int(np.searchsorted(t, t0, side="left"))
    hi = len(t) if t1 is None else int(np.searchsorted(t, t1, side="right"))
    return slice(lo, max(lo, hi))


def rate_decimate(channels: dict[str, np.ndarray], rate_hz: float) -> dict[str, np.ndarray]:
    """Min/max-decimate a block of 1 kHz rows (``time_s`` included) to about ``rate_hz`` points/s."""
    t = channels["time_s"]
    n = len(t)
    if n < 2:
        return {k: np.asarray(v, dtype=np.float64) for k, v in channels.items()}
    span_s = float(t[-1] - t[0]) + float(t[1] - t[0])
    max_points = max(2, int(np.ceil(span_s * rate_hz / 2.0)) * 2)
    rest = {k: v for k, v in channels.items() if k != "time_s"}
    t_out, out = minmax_decimate(t, rest, max_points)
    return {"time_s": np.asarray(t_out, dtype=np.float64), **{k: np.asarray(v, dtype=np.float64) for k, v in out.items()}}
