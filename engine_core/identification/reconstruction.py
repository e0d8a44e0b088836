"""Engine torque rebuilt from the closed loop (paper Eq. 7-17).

With the dyno holding the speed, the engine is inside a loop whose other parts are
known: the dyno PI (Table 4), the back-emf-compensated armature ``G_dyno`` (Table 2) and
the shaft ``G_sys = 1/(J s + B)`` (Table 3).  From the measured speed error alone,

    T_eng G_filter = [ref - err (1 + PI G_dyno G_sys)] G_filter / G_sys        (Eq. 17)

The improper ``1/G_sys`` is made causal by the low-pass ``G_filter``.  The controller and
armature are digital/ZOH on the bench, so their part is rebuilt exactly in discrete time;
only ``G_filter (J s + B)`` is discretised (Tustin, cutoff far below Nyquist).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from engine_core.errors import ConfigError
from engine_core.plant.params import BenchParams

RPM_TO_RAD_S = np.pi / 30.0


@dataclass(frozen=True)
class LowPass:
    """Butterworth ``G_filter`` of the given order and cutoff, discretised at ``dt_s``."""

    order: int
    cutoff_hz: float
    dt_s: float

    def __post_init__(self) -> None:
        if not 1 <= self.order <= 8:
            raise ConfigError("filter_order", f"{self.order} is outside the allowed range 1 to 8")
        if not 0.0 < self.cutoff_hz < 0.25 / self.dt_s:
            raise ConfigError("filter_cutoff_hz", f"{self.cutoff_hz:g} Hz must lie in (0, {0.25 / self.dt_s:g}) Hz")

    def continuous(self) -> tuple[np.ndarray, np.ndarray]:
        """Numerator and denominator of ``G_filter(s)`` (unit DC gain)."""
        b, a = signal.butter(self.order, 2.0 * np.pi * self.cutoff_hz, analog=True)
        return np.atleast_1d(b), a

    def discrete_with(self, extra_num: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tustin discretisation of ``G_filter(s) * extra_num(s)``."""
        b, a = self.continuous()
        num = np.polymul(b, extra_num)
        bd, ad = signal.bilinear(num, a, fs=1.0 / self.dt_s)
        return bd, ad

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Filter ``x`` causally, starting from its first value in steady state."""
        bd, ad = self.discrete_with(np.array([1.0]))
        zi = signal.lfilter_zi(bd, ad) * x[0]
        return signal.lfilter(bd, ad, x, zi=zi)[0]


@dataclass(frozen=True)
class TorqueReconstruction:
    """Reconstructed engine torque and its parts (all 1-D, Nm, on the record's time base)."""

    torque_filtered_nm: np.ndarray
    shaft_torque_filtered_nm: np.ndarray
    dyno_torque_filtered_nm: np.ndarray


def reconstruct_engine_torque(
    speed_error_rpm: np.ndarray,
    speed_reference_rpm: float,
    control_voltage_start_v: float,
    params: BenchParams,
    lowpass: LowPass,
) -> TorqueReconstruction:
    """Rebuild ``T_eng G_filter`` from the measured speed error (Eq. 17).

    Parameters
    ----------
    speed_error_rpm : ndarray, shape (n,)
        ``ref - spd`` as measured by the bench, at ``lowpass.dt_s``.
    speed_reference_rpm
        The dyno's (constant) speed reference.
    control_voltage_start_v
        The dyno PI's output at the first sample (its integrator state), so the result
        is in absolute units; the bench software knows its own controller state.
    params
        The known loop: dyno PI gains, armature and shaft parameters.
    lowpass
        ``G_filter``.

    Notes
    -----
    ``T_eng = (J s + B) spd - Kt i`` with ``spd = ref - err``; ``Kt i`` follows from
    ``V_ctrl = P e + I sum(e) dt`` (forward-Euler PI at the control rate, the bench's own
    law) through the ZOH armature ``L di/dt = V_ctrl - R i`` (the bias voltage cancels the
    back-emf, Eq. 5-6).  ``T_dyno = -Kt i`` is the torque the dyno absorbs.
    """
    dt = lowpass.dt_s
    d, s, k = params.dyno, params.shaft, params.controller
    e = np.asarray(speed_error_rpm, dtype=float) * RPM_TO_RAD_S
    # The bench integrates before it outputs: V[0] = P e[0] + I (x_before + e[0] dt).
    integ_before = (control_voltage_start_v - k.proportional_v_per_rad_s * e[0]) / k.integral_v_per_rad - e[0] * dt
    v_ctrl = k.proportional_v_per_rad_s * e + k.integral_v_per_rad * (integ_before + np.cumsum(e) * dt)
    # ZOH armature with back-emf compensated: i[k+1] = a i[k] + (1 - a)/R V_ctrl[k].
    a = np.exp(-d.armature_resistance_ohm * dt / d.armature_inductance_h)
    i0 = control_voltage_start_v / d.armature_resistance_ohm
    current = signal.lfilter([0.0, (1.0 - a) / d.armature_resistance_ohm], [1.0, -a], v_ctrl, zi=[i0])[0]
    motor_torque = d.torque_constant_nm_per_a * current
    speed = (speed_reference_rpm - np.asarray(speed_error_rpm, dtype=float)) * RPM_TO_RAD_S
    bd, ad = lowpass.discrete_with(np.array([s.inertia_kgm2, s.friction_nms_per_rad]))
    shaft = signal.lfilter(bd, ad, speed, zi=signal.lfilter_zi(bd, ad) * speed[0])[0]
    dyno_f = lowpass.apply(motor_torque)
    return TorqueReconstruction(shaft - dyno_f, shaft, -dyno_f)
