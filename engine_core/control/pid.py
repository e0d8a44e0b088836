"""Discrete PID for the throttle: velocity form, derivative on measurement, limits.

The velocity (incremental) form makes gain changes bumpless (the gains scale the
increments, not an accumulated state) and gives anti-windup for free: the output is
clamped and the next increment starts from the clamped value.  A feed-forward term
(the disturbance observer's compensation) is added *before* the limits, so the whole
command goes through one rate and range limiter, and the PID's own state is
back-calculated as ``applied - feedforward``: one anti-windup scheme for the sum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class PIDGains:
    """PID gains on an error in rpm, output in throttle degrees.

    ``C(s) = kp + ki/s + kd s / (1 + tf_s s)``.
    """

    kp_deg_per_rpm: float
    ki_deg_per_rpm_s: float
    kd_deg_s_per_rpm: float = 0.0
    derivative_filter_s: float = 0.01


@dataclass(frozen=True)
class ActuatorLimits:
    """Throttle command saturation [deg] and rate limit [deg/s]."""

    min_deg: float = 0.0
    max_deg: float = 30.0
    rate_deg_per_s: float = 200.0


class VelocityPID:
    """Discrete velocity-form PID with a first-order derivative filter.

    Parameters
    ----------
    dt_s
        Sample time [s].
    output_start_deg
        Output at the first sample (the operating-point throttle), for a bumpless start.
    limits
        Saturation and rate limit of the output.
    """

    def __init__(self, dt_s: float, output_start_deg: float, limits: ActuatorLimits | None = None) -> None:
        self.dt_s = dt_s
        self.limits = limits or ActuatorLimits()
        self.output_deg = output_start_deg  # the PID's share of the applied command
        self.applied_deg = output_start_deg  # the limited command (PID + feed-forward)
        self._prev_error = math.nan
        self._prev_d = 0.0
        self._prev_meas = math.nan
        self.saturated = False

    def step(self, error_rpm: float, measurement_rpm: float, gains: PIDGains, feedforward_deg: float = 0.0) -> float:
        """Advance one sample and return the range- and rate-limited command ``PID + feedforward_deg`` [deg]."""
        if math.isnan(self._prev_error):
            self._prev_error, self._prev_meas = error_rpm, measurement_rpm
        a = gains.derivative_filter_s / (gains.derivative_filter_s + self.dt_s)
        # Filtered derivative of the measurement (no setpoint kick), sign as of the error.
        d = a * self._prev_d - (1.0 - a) * gains.kd_deg_s_per_rpm * (measurement_rpm - self._prev_meas) / self.dt_s
        du = (
            gains.kp_deg_per_rpm * (error_rpm - self._prev_error)
            + gains.ki_deg_per_rpm_s * error_rpm * self.dt_s
            + (d - self._prev_d)
        )
        lim = self.limits
        max_du = lim.rate_deg_per_s * self.dt_s
        wanted = self.output_deg + du + feedforward_deg
        step = min(max(wanted - self.applied_deg, -max_du), max_du)
        out = min(max(self.applied_deg + step, lim.min_deg), lim.max_deg)
        self.saturated = out != wanted
        self.applied_deg = out
        self.output_deg = out - feedforward_deg  # back-calculation: the PID state follows what was applied
        self._prev_error, self._prev_meas, self._prev_d = error_rpm, measurement_rpm, d
        return out
