"""The cruise throttle controller plugged into the bench (paper §6-7), once per 1 ms period.

Command: ``u = PID + DOB``, the *sum* through one rate and range limiter
(:meth:`~engine_core.control.pid.VelocityPID.step` with the observer's compensation as
feed-forward), the PID's state back-calculated from what was applied (one anti-windup for
the sum), and every observer fed the applied throttle.  Gains and observer models are
blended by the schedule's weights at the applied throttle, except a measured-load
observer's: it is scheduled by the throttle the measured load implies in steady state (a
table of the design's plant), because weights that follow the applied throttle would feed
its own compensation back into its gain (3 / 5 / 10 deg inverses differ 5x in DC gain) and
make the feed-forward chatter.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from engine_core.control.disturbance_observer import DisturbanceObserver
from engine_core.control.gain_schedule import GainSchedule
from engine_core.control.pid import ActuatorLimits, VelocityPID
from engine_core.plant import layout as L

if TYPE_CHECKING:
    from engine_core.control.cruise import CruiseDesign

RPM_TO_RAD_S = math.pi / 30.0


class CruiseController:
    """Throttle [deg] from the previous sample's measurements for controller ``kind``."""

    def __init__(
        self,
        design: CruiseDesign,
        kind: str,
        speed_rpm: float,
        throttle0_deg: float,
        load0_nm: float,
        dt_s: float,
        load_table: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        cfg = design.config
        self.kind = kind
        self.speed_rpm = speed_rpm  # the operating point the observers' deviations are taken from
        self.reference_rpm = speed_rpm  # the PID's reference: a live session ramps it to a new set-point
        self.throttle0 = throttle0_deg
        self.load0 = load0_nm
        self.limits = ActuatorLimits(0.0, cfg.max_throttle_deg, cfg.throttle_rate_deg_per_s)
        self.pid = VelocityPID(dt_s, throttle0_deg, self.limits)
        if kind == "fixed_pid":
            self.schedule = GainSchedule((cfg.fixed_throttle_deg,), (design.fixed_gains,), "clamp")
        elif kind == "gain_scheduled_matched_ms" and design.matched is not None:
            self.schedule = design.matched
        else:
            self.schedule = design.schedule
        single = cfg.dob.model == "single"
        self.observers: list[DisturbanceObserver] = []
        if kind == "gain_scheduled_dob":
            designs = design.observers["single"][:1] if single else design.observers["scheduled"]
            self.observers = [DisturbanceObserver(o, dt_s) for o in designs]
        elif kind == "gain_scheduled_dob_measured":
            designs = design.observers["measured"][:1] if single else design.observers["measured"]
            self.observers = [DisturbanceObserver(o, dt_s) for o in designs]
        self.load_table = load_table
        self._ff_deg = 0.0
        self._ff_outs = [0.0] * len(self.observers)
        self.speed_alpha = 1.0 - math.exp(-2.0 * math.pi * cfg.speed_filter_hz * dt_s)
        self._speed_filtered = speed_rpm

    @property
    def applied(self) -> float:
        """The last applied throttle command [deg]."""
        return self.pid.applied_deg

    def __call__(self, time_s: float, previous: np.ndarray) -> float:
        """Throttle command [deg] from the previous sample's measurements."""
        first = math.isnan(previous[L.O_TIME])
        raw = self.speed_rpm if first else float(previous[L.O_SPEED_MEAS])
        self._speed_filtered += self.speed_alpha * (raw - self._speed_filtered)
        meas = self._speed_filtered
        # Scheduled by the applied throttle: the operating point the plant is actually at.
        applied = self.pid.applied_deg
        comp = 0.0
        if self.observers:
            weights = self.schedule.weights(applied) if len(self.observers) > 1 else [1.0]
            if self.kind == "gain_scheduled_dob_measured":
                load = self.load0 if first else float(previous[L.O_LOAD])
                if len(self.observers) > 1 and self.load_table is not None:
                    weights = self.schedule.weights(float(np.interp(load, *self.load_table)))
                # Velocity-form blending, as the PID's gains: each observer's output *increment*
                # is weighted, so the compensation integrates dthr = sum_j w_j G_j^-1 dT along
                # the load instead of applying one point's inverse to the whole deviation.
                outs = [o.step(0.0, load - self.load0) for o in self.observers]
                self._ff_deg += sum(w * (y - y0) for w, y, y0 in zip(weights, outs, self._ff_outs, strict=True))
                self._ff_outs = outs
                comp = self._ff_deg
            else:
                dev_thr = applied - self.throttle0
                dev_w = (meas - self.speed_rpm) * RPM_TO_RAD_S
                comp = sum(w * o.step(dev_thr, dev_w) for w, o in zip(weights, self.observers, strict=True))
        return self.pid.step(self.reference_rpm - meas, meas, self.schedule.gains_at(applied), comp)
