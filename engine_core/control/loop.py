"""Speed-loop analysis: identified engine model + shaft, a PID, margins, Ms, poles.

With the dyno in torque mode the cruise loop is ``throttle -> G_eng -> torque ->
G_sys = 1/(J s + B) -> speed``.  ``G_eng`` is an identified linear model (discrete at
its own ``dt_s``, or continuous); frequency responses are evaluated exactly on a grid
below the model's Nyquist frequency, the controller and shaft in continuous time (the
bench controller runs at 1 kHz, far above the loop bandwidth).  Margins come from
python-control on the loop's frequency-response data; closed-loop poles (z-plane for a
discrete model) from the sampled loop at the model's rate with the PID Tustin-discretised,
which also covers models whose pure delay leaves poles at z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import control as ct
import numpy as np

from engine_core.control.pid import PIDGains
from engine_core.plant.params import ShaftParams

RAD_S_TO_RPM = 30.0 / np.pi


@dataclass(frozen=True)
class SpeedLoopPlant:
    """Throttle [deg] -> speed [rpm] around an operating point."""

    engine: Any  # a python-control system, throttle deg -> torque Nm
    shaft: ShaftParams = field(default_factory=ShaftParams)
    speed_filter_hz: float | None = None  # first-order low-pass on the measured speed

    @classmethod
    def from_model(cls, model: Any, shaft: ShaftParams | None = None, speed_filter_hz: float | None = None) -> SpeedLoopPlant:
        """From an identified model with ``to_control()``."""
        return cls(model.to_control(), shaft or ShaftParams(), speed_filter_hz)

    def _filter_tf(self) -> ct.TransferFunction:
        if self.speed_filter_hz is None:
            return ct.tf([1.0], [1.0])
        return ct.tf([1.0], [1.0 / (2.0 * np.pi * self.speed_filter_hz), 1.0])

    @property
    def max_frequency_rad_s(self) -> float:
        """Upper end of the analysis grid: 0.8 x the model's Nyquist frequency, or 500 rad/s."""
        dt = self.engine.dt
        return 0.8 * np.pi / dt if dt not in (0, None, True) else 500.0

    def grid(self, n: int = 600) -> np.ndarray:
        """Log-spaced analysis frequencies [rad/s]."""
        return np.geomspace(1e-2, self.max_frequency_rad_s, n)

    def engine_response(self, omega: np.ndarray) -> np.ndarray:
        """G_eng at ``omega`` [rad/s] (on the unit circle for a discrete model)."""
        return np.asarray(self.engine(np.exp(1j * omega * self.engine.dt) if self.engine.dt not in (0, None) else 1j * omega)).ravel()

    def shaft_response(self, omega: np.ndarray) -> np.ndarray:
        """G_sys in rpm per Nm."""
        return RAD_S_TO_RPM / (self.shaft.inertia_kgm2 * 1j * omega + self.shaft.friction_nms_per_rad)

    def response(self, omega: np.ndarray) -> np.ndarray:
        """Throttle -> measured (filtered) speed, rpm per deg."""
        f = 1.0 if self.speed_filter_hz is None else 1.0 / (1.0 + 1j * omega / (2.0 * np.pi * self.speed_filter_hz))
        return self.engine_response(omega) * self.shaft_response(omega) * f

    @property
    def discrete(self) -> bool:
        """Whether the engine model is discrete-time."""
        return self.engine.dt not in (0, None)

    def system(self) -> ct.StateSpace:
        """Throttle -> speed [rpm] as one python-control system in the model's time domain
        (the shaft ZOH-discretised at the model's ``dt`` for a discrete model)."""
        g_sys = ct.tf([RAD_S_TO_RPM], [self.shaft.inertia_kgm2, self.shaft.friction_nms_per_rad]) * self._filter_tf()
        if self.discrete:
            g_sys = ct.sample_system(g_sys, self.engine.dt, method="zoh")
        return ct.ss(ct.series(self.engine, g_sys))


def pid_response(gains: PIDGains, omega: np.ndarray) -> np.ndarray:
    """``C(j omega) = kp + ki/(j omega) + kd j omega / (1 + tf j omega)``."""
    s = 1j * omega
    return gains.kp_deg_per_rpm + gains.ki_deg_per_rpm_s / s + gains.kd_deg_s_per_rpm * s / (1.0 + gains.derivative_filter_s * s)


def pid_system(gains: PIDGains) -> ct.TransferFunction:
    """The PID as a python-control transfer function."""
    s = ct.tf("s")
    return gains.kp_deg_per_rpm + gains.ki_deg_per_rpm_s / s + gains.kd_deg_s_per_rpm * s / (1 + gains.derivative_filter_s * s)


@dataclass(frozen=True)
class LoopReport:
    """Robustness of one loop: margins, sensitivity peak, crossover, closed-loop poles."""

    ms: float
    gain_margin: float
    phase_margin_deg: float
    crossover_rad_s: float
    closed_loop_poles: tuple[complex, ...]
    stable: bool
    pole_domain: str = "z"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (poles as [re, im] pairs)."""
        return {
            "ms": self.ms,
            "gain_margin": self.gain_margin,
            "phase_margin_deg": self.phase_margin_deg,
            "crossover_rad_s": self.crossover_rad_s,
            "closed_loop_poles": [[float(p.real), float(p.imag)] for p in self.closed_loop_poles],
            "stable": self.stable,
            "pole_domain": self.pole_domain,
        }


def analyse_loop(plant: SpeedLoopPlant, controller_response: np.ndarray, omega: np.ndarray, controller_sys: Any | None) -> LoopReport:
    """Margins and Ms from the loop's frequency response; poles from state space when given."""
    loop = controller_response * plant.response(omega)
    ms = float(np.max(1.0 / np.abs(1.0 + loop)))
    gm, pm, _, _, wc, _ = ct.stability_margins(ct.frd(loop, omega))
    poles: tuple[complex, ...] = ()
    stable = bool(np.isfinite(ms))
    if controller_sys is not None:
        if plant.discrete:
            controller_sys = ct.sample_system(controller_sys, plant.engine.dt, method="tustin")
        cl = ct.feedback(ct.series(controller_sys, plant.system()), 1)
        poles = tuple(complex(p) for p in ct.poles(cl))
        stable = bool(np.all(np.abs(poles) < 1.0)) if plant.discrete else bool(np.all(np.real(poles) < 0.0))
    stable = stable and bool(np.isfinite(gm) or np.isinf(gm))
    return LoopReport(ms, float(gm), float(pm), float(wc), poles, stable, "z" if plant.discrete else "s")


def closed_loop_poles(plant: SpeedLoopPlant, gains: PIDGains) -> tuple[tuple[complex, ...], bool]:
    """Closed-loop poles of the PID loop (z-plane for a discrete model) and stability."""
    c = pid_system(gains)
    if plant.discrete:
        c = ct.sample_system(c, plant.engine.dt, method="tustin")
    poles = tuple(complex(p) for p in ct.poles(ct.feedback(ct.series(c, plant.system()), 1)))
    stable = bool(np.all(np.abs(poles) < 1.0)) if plant.discrete else bool(np.all(np.real(poles) < 0.0))
    return poles, stable


def analyse_pid(plant: SpeedLoopPlant, gains: PIDGains, omega: np.ndarray | None = None) -> LoopReport:
    """:func:`analyse_loop` for a PID."""
    w = plant.grid() if omega is None else omega
    return analyse_loop(plant, pid_response(gains, w), w, pid_system(gains))
