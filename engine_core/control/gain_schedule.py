"""Gain scheduling: an explicit table of PID gains by throttle and a named off-grid rule.

``clamp`` (default) holds the end gains outside the table: plant.md warns that the
engine's gain rises again above ~12 deg (boost), so extrapolating the 5 -> 10 deg trend
would be wrong.  ``extrapolate`` continues the end segments linearly (floored at 0).
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from typing import Literal

from engine_core.control.pid import PIDGains
from engine_core.errors import ConfigError

OffGridRule = Literal["clamp", "extrapolate"]


@dataclass(frozen=True)
class GainSchedule:
    """PID gains at scheduling throttles, linearly interpolated in between."""

    throttle_deg: tuple[float, ...]
    gains: tuple[PIDGains, ...]
    rule: OffGridRule = "clamp"

    def __post_init__(self) -> None:
        if len(self.throttle_deg) != len(self.gains) or not self.gains:
            raise ConfigError("schedule", "needs one set of gains per scheduling throttle")
        if any(b <= a for a, b in zip(self.throttle_deg, self.throttle_deg[1:], strict=False)):
            raise ConfigError("schedule.throttle_deg", "scheduling throttles must increase strictly")

    def segment(self, throttle_deg: float) -> tuple[int, float]:
        """The table segment ``j`` and fraction ``f`` at ``throttle_deg``: weight ``1 - f`` on point j, ``f`` on j + 1."""
        x = self.throttle_deg
        n = len(x)
        if n == 1:
            return 0, 0.0
        t = min(max(throttle_deg, x[0]), x[-1]) if self.rule == "clamp" else throttle_deg
        j = min(max(bisect.bisect_left(x, t) - 1, 0), n - 2)
        return j, (t - x[j]) / (x[j + 1] - x[j])

    def weights(self, throttle_deg: float) -> list[float]:
        """Interpolation weights of the scheduling points at ``throttle_deg`` (sum to 1)."""
        if len(self.throttle_deg) == 1:
            return [1.0]
        j, f = self.segment(throttle_deg)
        w = [0.0] * len(self.throttle_deg)
        w[j], w[j + 1] = 1.0 - f, f
        return w

    def gains_at(self, throttle_deg: float) -> PIDGains:
        """Interpolated gains at ``throttle_deg`` under the schedule's rule (each floored at 0).

        Two points at most carry weight, so only they are blended (this runs at 1 kHz).
        """
        j, f = self.segment(throttle_deg)
        a = self.gains[j]
        if f == 0.0:
            return a
        b = self.gains[j + 1]
        g = 1.0 - f
        return PIDGains(
            max(g * a.kp_deg_per_rpm + f * b.kp_deg_per_rpm, 0.0),
            max(g * a.ki_deg_per_rpm_s + f * b.ki_deg_per_rpm_s, 0.0),
            max(g * a.kd_deg_s_per_rpm + f * b.kd_deg_s_per_rpm, 0.0),
            max(g * a.derivative_filter_s + f * b.derivative_filter_s, 1e-4),
        )
