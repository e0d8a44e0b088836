"""Speed-loop analysis: identified engine model + shaft, a PID, margins, Ms, poles.

With the dyno in torque mode the cruise loop is ``throttle -> G_eng -> torque ->
G_sys = 1/(J s + B) -> speed``.  ``G_eng`` is an identified linear model (discrete at
its own ``dt_s``, or continuous); frequency responses are evaluated exactly on a grid
below the model's Nyquist frequency, the controller and shaft in continuous time (the
bench controller runs at 1 kHz, far above the loop bandwidth).  Margins come from
python-control's method on the loop's frequency-response data (:func:`loop_margins`); closed-loop poles (z-plane for a
discrete model) from the sampled loop at the model's rate with the PID Tustin-discretised,
which also covers models whose pure delay leaves poles at z = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import control as ct
import numpy as np
import scipy.interpolate
import scipy.optimize

from engine_core.control.pid import PIDGains
from engine_core.plant.params import ShaftParams

RAD_S_TO_RPM = 30.0 / np.pi


def frequency_response(sys: Any, omega: np.ndarray) -> np.ndarray:
    """SISO frequency response of a python-control system at ``omega`` [rad/s] (unit circle if discrete).

    A state-space system is evaluated with one batched solve of ``(x I - A) v = B`` over the
    whole grid (python-control's own call solves one frequency at a time, 100x slower).
    """
    dt = sys.dt
    x = np.exp(1j * omega * dt) if dt not in (0, None) else 1j * omega
    if isinstance(sys, ct.StateSpace):
        a, b, c, d = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
        n = a.shape[0]
        if n == 0:
            return np.full(omega.shape, complex(d[0, 0]))
        m = x[:, None, None] * np.eye(n)[None] - a[None]
        v = np.linalg.solve(m, np.broadcast_to(b, (len(x), n, 1)))
        return (c @ v)[:, 0, 0] + d[0, 0]
    return np.asarray(sys(x)).ravel()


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
        return frequency_response(self.engine, omega)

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
        """Throttle -> speed [rpm] as one python-control system in the model's time domain.

        For a discrete model the shaft is ZOH-discretised at the model's ``dt``.
        """
        # in state space before sampling: a sampled transfer function's numerator starts with a zero
        # that scipy would strip with a "badly conditioned" warning on the way to state space
        g_sys = ct.ss(ct.tf([RAD_S_TO_RPM], [self.shaft.inertia_kgm2, self.shaft.friction_nms_per_rad]) * self._filter_tf())
        if self.discrete:
            g_sys = ct.sample_system(g_sys, self.engine.dt, method="zoh")
        return ct.ss(ct.series(self.engine, g_sys))


@dataclass(frozen=True)
class TorqueLoopPlant:
    """Throttle [deg] -> engine torque [Nm] with the dyno holding the speed (validation, Fig. 15).

    The torque PI runs at the model's rate on the previous sample's torque, so the loop
    carries one sample of feedback delay, included here so the tuning sees it.
    """

    engine: Any  # a discrete python-control system, throttle deg -> torque Nm

    @property
    def max_frequency_rad_s(self) -> float:
        """Upper end of the analysis grid: 0.8 x the model's Nyquist frequency."""
        return 0.8 * np.pi / float(self.engine.dt)

    def grid(self, n: int = 600) -> np.ndarray:
        """Log-spaced analysis frequencies [rad/s]."""
        return np.geomspace(1e-2, self.max_frequency_rad_s, n)

    def response(self, omega: np.ndarray) -> np.ndarray:
        """Throttle -> fed-back torque, Nm per deg (model response times the one-sample delay)."""
        return frequency_response(self.engine, omega) / np.exp(1j * omega * self.engine.dt)

    discrete = True

    def system(self) -> ct.StateSpace:
        """The model followed by the one-sample feedback delay."""
        unit_delay = ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], self.engine.dt)  # z^-1, built as state space (no tf2ss)
        return ct.ss(ct.series(self.engine, unit_delay))


LoopPlant = SpeedLoopPlant | TorqueLoopPlant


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
    """Robustness of one loop: margins, sensitivity peak, crossover, closed-loop poles.

    ``ms`` is infinite for an unstable closed loop: its sensitivity has an unstable pole, so the
    peak of ``|S|`` on a frequency grid is not a sensitivity peak at all (1.55 was reported for a
    loop whose nonlinear run oscillated at 630 rpm peak to peak).  JSON carries it as ``null``.
    """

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
            "ms": finite_or_none(self.ms),
            "gain_margin": self.gain_margin,
            "phase_margin_deg": self.phase_margin_deg,
            "crossover_rad_s": self.crossover_rad_s,
            "closed_loop_poles": [[float(p.real), float(p.imag)] for p in self.closed_loop_poles],
            "stable": self.stable,
            "pole_domain": self.pole_domain,
        }


def loop_margins(loop: np.ndarray, omega: np.ndarray) -> tuple[float, float, float]:
    """Gain margin, phase margin [deg] and gain-crossover frequency [rad/s] of loop data ``L(j omega)``.

    python-control's FRD method (``stability_margins`` of an interpolating ``frd``): a cubic
    parametric spline through the data weighted ``1 / (|L| + 0.001)``, each phase crossing of
    -180 deg with ``Re L <= 0`` and each gain crossing refined by ``brentq`` on the spline, the
    margins closest to 1 (gain) and 0 (phase) kept.  Same spline, same roots; python-control
    evaluates the spline one frequency at a time, so on a 4000-point grid its call cost 0.2 s,
    the tuning's largest cost.  ``omega`` increasing, more than 3 points.
    """
    tck, _ = scipy.interpolate.splprep(u=omega, x=[loop.real, loop.imag], w=1.0 / (np.abs(loop) + 0.001), s=0.0, k=3)

    def at(w: Any) -> Any:
        re, im = scipy.interpolate.splev(w, tck)
        return np.asarray(re) + 1j * np.asarray(im)

    on_grid = at(omega)
    idx = np.where(np.diff(np.sign(np.angle(-on_grid))))[0]
    idx = idx[np.real(on_grid[idx]) <= 0]
    w_180 = np.array([scipy.optimize.brentq(lambda w: np.angle(-at(w)), omega[i], omega[i + 1]) for i in idx])
    idx = np.where(np.diff(np.sign(np.abs(on_grid) - 1.0)))[0]
    w_c = np.array([scipy.optimize.brentq(lambda w: np.abs(at(w)) - 1.0, omega[i], omega[i + 1]) for i in idx])
    with np.errstate(divide="ignore"):
        gms = 1.0 / np.abs(at(w_180)) if w_180.size else np.zeros(0)
        gm = float(gms[np.argmin(np.abs(np.log(gms)))]) if gms.size and not np.isinf(gms).all() else float("inf")
    if not w_c.size:
        return gm, float("inf"), float("nan")
    pms = np.remainder(np.angle(at(w_c), deg=True), 360.0) - 180.0
    k = int(np.argmin(np.abs(pms)))
    return gm, float(pms[k]), float(w_c[k])


def analyse_loop(plant: LoopPlant, controller_response: np.ndarray, omega: np.ndarray, controller_sys: Any | None) -> LoopReport:
    """Margins and Ms from the loop's frequency response; poles from state space when given."""
    loop = controller_response * plant.response(omega)
    ms = float(np.max(1.0 / np.abs(1.0 + loop)))
    gm, pm, wc = loop_margins(loop, omega)
    poles: tuple[complex, ...] = ()
    stable = bool(np.isfinite(ms))
    if controller_sys is not None:
        if plant.discrete:
            controller_sys = ct.sample_system(controller_sys, plant.engine.dt, method="tustin")
        cl = ct.feedback(ct.series(controller_sys, plant.system()), 1)
        poles = tuple(complex(p) for p in ct.poles(cl))
        stable = bool(np.all(np.abs(poles) < 1.0)) if plant.discrete else bool(np.all(np.real(poles) < 0.0))
    stable = stable and bool(np.isfinite(gm) or np.isinf(gm))
    return LoopReport(ms if stable else math.inf, float(gm), float(pm), float(wc), poles, stable, "z" if plant.discrete else "s")


def finite_or_none(value: float) -> float | None:
    """``value``, or ``None`` for an infinite one (an unstable loop's Ms): JSON has no infinity."""
    return value if math.isfinite(value) else None


def ms_text(ms: float) -> str:
    """An Ms for a report line: two decimals, or "unbounded (unstable)" for an unstable loop's."""
    return f"{ms:.2f}" if math.isfinite(ms) else "unbounded (unstable)"


def closed_loop_poles(plant: LoopPlant, gains: PIDGains) -> tuple[tuple[complex, ...], bool]:
    """Closed-loop poles of the PID loop (z-plane for a discrete model) and stability."""
    c = pid_system(gains)
    if plant.discrete:
        c = ct.sample_system(c, plant.engine.dt, method="tustin")
    poles = tuple(complex(p) for p in ct.poles(ct.feedback(ct.series(c, plant.system()), 1)))
    stable = bool(np.all(np.abs(poles) < 1.0)) if plant.discrete else bool(np.all(np.real(poles) < 0.0))
    return poles, stable


def analyse_pid(plant: LoopPlant, gains: PIDGains, omega: np.ndarray | None = None) -> LoopReport:
    """:func:`analyse_loop` for a PID."""
    w = plant.grid() if omega is None else omega
    return analyse_loop(plant, pid_response(gains, w), w, pid_system(gains))
