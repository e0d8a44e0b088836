"""Metrics of a cruise run: max deviation, RMSE (Eq. 27), a robust recovery time, throttle use.

Recovery time.  A band crossing is a fragile event: a speed hovering at the band's edge, or
one encoder-noise spike, would move "the last sample outside the band" by the length of the
whole ramp.  So:

* gaps inside the band shorter than ``min_dwell_s`` do not end an excursion, so chatter at
  the edge is one excursion; it is counted when it lasts at least ``min_dwell_s`` and either
  holds one stretch outside at least ``min_dwell_s`` long or spends at least
  :data:`CHATTER_OUTSIDE_FRACTION` of its time outside.  A train of 1 ms noise spikes (3 % of
  the samples outside, every gap shorter than the dwell) is then no excursion; counted whole,
  it had moved the recovery from 1.4 s to 10.0 s;
* the clock starts when the load stops changing (the end of a ramp, the last step): the
  controller cannot have recovered while the disturbance is still moving;
* ``recovery_time_s`` is the end of the last counted excursion after that instant (0 when
  the speed is inside the band from then on), and the run has ``recovered`` when it then
  stays inside for at least ``min_dwell_s`` before the end.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from engine_core.simulation import SimulationResult

#: Minimum dwell [s]: 50 samples at 1 kHz, five times the 40 Hz speed filter's time constant
#: (4 ms), so a noise spike never counts, yet a tenth of the shortest load transient (0.5 s)
#: of the paper's profiles, so a real excursion always does.
MIN_DWELL_S = 0.05
#: Share of its time a chattering excursion (short stretches outside, short gaps inside) must spend
#: outside the band to count: a speed hovering at the band's edge under noise is outside about half
#: the time, isolated noise spikes a few per cent of it.
CHATTER_OUTSIDE_FRACTION = 0.2


@dataclass(frozen=True)
class Recovery:
    """Recovery of a speed error into its band after the load settled."""

    recovery_time_s: float
    recovered: bool
    load_settled_s: float


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the True runs of ``mask`` (stop exclusive)."""
    if not mask.any():
        return []
    d = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def recovery(
    time_s: np.ndarray, error_rpm: np.ndarray, band_rpm: float, load_settled_s: float, min_dwell_s: float = MIN_DWELL_S
) -> Recovery:
    """Robust recovery time (see the module docstring) of ``error_rpm`` sampled at ``time_s``."""
    dt = float(time_s[1] - time_s[0]) if len(time_s) > 1 else 1e-3
    n_dwell = max(round(min_dwell_s / dt), 1)
    if float(time_s[-1]) + dt - load_settled_s < min_dwell_s:
        # the load still changed within the run's last dwell (a run shorter than its ramp): nothing recovered
        # yet, and a recovery time of 0 would say it had (found in review: a 10 s sweep member of the 2-12 s ramp)
        return Recovery(0.0, False, load_settled_s)
    raw = np.abs(error_rpm) > band_rpm
    outside = raw.copy()
    # Close short gaps inside the band, then keep the excursions that are long and really outside.
    for a, b in _runs(~outside):
        if b - a < n_dwell and a > 0 and b < len(outside):
            outside[a:b] = True
    long_runs = [(a, b) for a, b in _runs(raw) if b - a >= n_dwell]

    def counts(a: int, b: int) -> bool:
        if b - a < n_dwell:
            return False
        return any(a <= x < b for x, _ in long_runs) or raw[a:b].mean() >= CHATTER_OUTSIDE_FRACTION

    counted = [(a, b) for a, b in _runs(outside) if counts(a, b)]
    after = [(a, b) for a, b in counted if time_s[b - 1] >= load_settled_s]
    if not after:
        return Recovery(0.0, True, load_settled_s)
    end = after[-1][1]
    recovered = bool(len(time_s) - end >= n_dwell)
    return Recovery(float(time_s[end - 1] + dt - load_settled_s), recovered, load_settled_s)


def load_settled_s(time_s: np.ndarray, load_nm: np.ndarray, tol_nm: float = 1e-6) -> float:
    """The last time the load torque changed (0 for a constant load)."""
    moving = np.flatnonzero(np.abs(np.diff(load_nm)) > tol_nm)
    return float(time_s[moving[-1] + 1]) if len(moving) else float(time_s[0])


def cruise_metrics(
    result: SimulationResult, speed_rpm: float, band_rpm: float, max_throttle_deg: float, throttle_rate_deg_per_s: float
) -> dict[str, Any]:
    """Max deviation, reference-tracking RMSE (Eq. 27), recovery time, peak throttle, saturation time, throttle rate.

    ``rate_limited_fraction`` is the share of control steps the throttle command moved at its rate
    limit ``throttle_rate_deg_per_s`` (within 1 %).
    """
    ch = result.channels
    t = ch["time_s"]
    err = ch["speed_rpm"] - speed_rpm
    rec = recovery(t, err, band_rpm, load_settled_s(t, ch["load_torque_nm"]))
    thr = ch["throttle_command_deg"]
    dt = float(t[1] - t[0]) if len(t) > 1 else 1e-3
    return {
        "max_deviation_rpm": float(np.max(np.abs(err))),
        "rmse_rpm": float(np.sqrt(np.mean(err**2))),
        "rmse_window_s": [float(t[0]), float(t[-1] + dt)],
        "recovery_time_s": rec.recovery_time_s if rec.recovered else None,
        "recovery_from_s": rec.load_settled_s,
        "recovered": rec.recovered,
        "band_rpm": band_rpm,
        "min_dwell_s": MIN_DWELL_S,
        "peak_throttle_deg": float(np.max(thr)),
        "max_throttle_rate_deg_per_s": float(np.max(np.abs(np.diff(thr))) / dt) if len(thr) > 1 else 0.0,
        "rate_limited_fraction": float(np.mean(np.abs(np.diff(thr)) / dt >= 0.99 * throttle_rate_deg_per_s))
        if len(thr) > 1
        else 0.0,
        "saturation_time_s": float(np.sum((thr >= max_throttle_deg - 1e-9) | (thr <= 1e-9)) * dt),
        "status": result.status,
    }
