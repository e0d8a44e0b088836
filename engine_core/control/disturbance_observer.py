"""Disturbance observer for the cruise loop (paper §7, Eq. 22-26).

The load enters at the shaft, not at the plant input, so the observer estimates the
throttle that would produce the load torque and adds it to the command:

* measurable load (Eq. 22): ``thr_dist = T_load Q G_idsm^-1``;
* unmeasurable load (Eq. 26): ``thr_dis = thr Q - spd G_sys^-1 Q G_idsm^-1``.

The identified ``G_idsm`` carries an explicit dead time (the induction-to-power delay).
An inverse cannot undo a delay, so the throttle path is delayed by the same dead time
(``thr e^{-s T_d} Q``), which compares the speed-inferred throttle with the throttle that
actually produced that speed, as a Smith predictor does.  ``delay_s = 0`` is the paper's
form.

Everything runs on deviations from the operating point the run starts at.  ``G_idsm``
must be minimum phase (a non-minimum-phase zero would make the inverse unstable); zeros
far above the control rate are dropped as negligible.  The Q filter
``1/(tau s + 1)^n`` must have an order that makes each filtered inverse proper:
``n >= reldeg(G_idsm)`` for Eq. 22 and ``n >= reldeg(G_idsm) + 1`` for Eq. 26.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import signal

from engine_core.control.pid import PIDGains
from engine_core.errors import ConfigError, NonMinimumPhaseError
from engine_core.plant.params import ShaftParams

#: Sample time of the bench's control loop [s] (1 kHz).
CONTROL_DT_S = 1e-3
#: Zeros faster than the control loop's Nyquist frequency, pi / CONTROL_DT_S = 3142 rad/s, are
#: dropped: the 1 kHz observer cannot represent them (Tustin folds them onto z = -1).
NEGLIGIBLE_ZERO_RAD_S = np.pi / CONTROL_DT_S
#: A slow pole-zero pair is cancelled when both lie below this fraction of the PID's integral
#: corner ki/kp: a decade below it the integral action has 10x the proportional gain and
#: removes the pair's slow gain error long before the observer's inverse would.
SLOW_PAIR_CORNER_FRACTION = 0.1


class DiscreteFilter:
    """A SISO discrete filter in direct form II transposed, stepped one sample at a time.

    Coefficients and state are plain Python floats: one sample costs about a microsecond,
    which matters at 1 kHz inside a Python control loop.
    """

    def __init__(self, b: np.ndarray, a: np.ndarray) -> None:
        a = np.asarray(a, dtype=float)
        bn = np.asarray(b, dtype=float) / a[0]
        an = a / a[0]
        n = max(len(an), len(bn))
        self.b = [float(x) for x in np.pad(bn, (0, n - len(bn)))]
        self.a = [float(x) for x in np.pad(an, (0, n - len(an)))]
        self.z = [0.0] * (n - 1)

    def step(self, x: float) -> float:
        """Filter one sample."""
        b, a, z = self.b, self.a, self.z
        n = len(z)
        if n == 0:
            return b[0] * x
        y = b[0] * x + z[0]
        for k in range(n - 1):
            z[k] = b[k + 1] * x + z[k + 1] - a[k + 1] * y
        z[n - 1] = b[n] * x - a[n] * y
        return y


@dataclass(frozen=True)
class ObserverDesign:
    """The observer's continuous filters and the orders used."""

    kind: Literal["measured", "unmeasured"]
    q_order: int
    q_cutoff_hz: float
    required_order: int
    throttle_filter: tuple[np.ndarray, np.ndarray]  # Q (unmeasured) on throttle deviation
    measurement_filter: tuple[np.ndarray, np.ndarray]  # on load torque (measured) or speed rad/s (unmeasured)
    dropped_zeros: tuple[complex, ...]
    delay_s: float = 0.0
    model_order: tuple[int, int] = (0, 0)  # (poles, zeros) of G_idsm as used, after the simplification
    identified_order: tuple[int, int] = (0, 0)  # (poles, zeros) of the identified G_idsm

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary of the design."""
        return {
            "kind": self.kind,
            "q_order": self.q_order,
            "q_cutoff_hz": self.q_cutoff_hz,
            "required_order": self.required_order,
            "dropped_zeros": [[z.real, z.imag] for z in self.dropped_zeros],
            "delay_s": self.delay_s,
            "model_order": {"poles": self.model_order[0], "zeros": self.model_order[1]},
            "identified_order": {"poles": self.identified_order[0], "zeros": self.identified_order[1]},
        }


def slow_pair_rad_s(gains: PIDGains) -> float:
    """The slow-pair threshold [rad/s] of a point from its PID (``SLOW_PAIR_CORNER_FRACTION * ki/kp``)."""
    kp, ki = gains.kp_deg_per_rpm, gains.ki_deg_per_rpm_s
    return SLOW_PAIR_CORNER_FRACTION * ki / kp if kp > 0.0 else 0.0


def _model_polys(num: np.ndarray, den: np.ndarray, slow_pair: float = 0.0) -> tuple[np.ndarray, np.ndarray, tuple[complex, ...]]:
    """Minimum-phase check and simplification of ``G_idsm = num/den``.

    Zeros beyond :data:`NEGLIGIBLE_ZERO_RAD_S` are dropped (DC gain kept).  A real zero
    and a real pole both slower than ``slow_pair`` [rad/s] (:func:`slow_pair_rad_s`) are
    cancelled (leading coefficients kept): a 3-pole/1-zero fit spends such a pair on the
    slow boost drift, and its near-cancellation would put a huge, slow gain error into the
    inverse, which the PID's integral action handles better anyway.  What was dropped is
    reported in :class:`ObserverDesign` (``dropped_zeros``, ``model_order``).
    """
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
    zeros = list(np.roots(num)) if len(num) > 1 else []
    bad = [z for z in zeros if z.real >= 0.0]
    if bad:
        raise NonMinimumPhaseError(
            f"G_idsm has a non-minimum-phase zero at s = {bad[0]:.4g} rad/s; the observer needs a minimum-phase model"
        )
    poles = list(np.roots(den))
    dropped = [complex(z) for z in zeros if abs(z) > NEGLIGIBLE_ZERO_RAD_S]
    keep = [z for z in zeros if abs(z) <= NEGLIGIBLE_ZERO_RAD_S]
    dc = np.polyval(num, 0.0) / np.polyval(den, 0.0)
    for z in [z for z in keep if abs(z.imag) < 1e-12 and abs(z) < slow_pair]:
        slow = [p for p in poles if abs(p.imag) < 1e-12 and abs(p) < slow_pair]
        if slow:
            keep.remove(z)
            poles.remove(slow[0])
            dropped.append(complex(z))
            dc *= float(np.real(slow[0] / z)) if z != 0 else 1.0
    new_den = np.real(np.poly(poles))
    new_num = np.real(np.poly(keep)) if keep else np.array([1.0])
    new_num = new_num * dc * np.polyval(new_den, 0.0) / np.polyval(new_num, 0.0)
    return new_num, new_den, tuple(dropped)


def design_observer(
    model_num: np.ndarray,
    model_den: np.ndarray,
    *,
    kind: Literal["measured", "unmeasured"],
    q_cutoff_hz: float,
    q_order: int | None = None,
    shaft: ShaftParams | None = None,
    delay_s: float = 0.0,
    slow_pair_rad_s: float = 0.0,
) -> ObserverDesign:
    """Build the observer filters for ``G_idsm = num/den e^{-s delay_s}`` (deg -> Nm).

    ``slow_pair_rad_s`` is the slow pole-zero cancellation threshold of :func:`_model_polys`
    (0: none), normally :func:`slow_pair_rad_s` of the point's PID.
    """
    num, den, dropped = _model_polys(model_num, model_den, slow_pair_rad_s)
    id_num = np.trim_zeros(np.atleast_1d(np.asarray(model_num, dtype=float)), "f")
    identified = (len(np.atleast_1d(model_den)) - 1, max(len(id_num) - 1, 0))
    rel = (len(den) - 1) - (len(num) - 1)
    required = rel + (1 if kind == "unmeasured" else 0)
    order = required if q_order is None else q_order
    if order < required:
        raise ConfigError(
            "dob.q_order",
            f"{order} is too low: Q·G_idsm⁻¹{'·G_sys⁻¹' if kind == 'unmeasured' else ''} needs order >= {required} to be proper",
        )
    if not 0.0 < q_cutoff_hz <= 100.0:
        raise ConfigError("dob.q_cutoff_hz", f"{q_cutoff_hz:g} Hz is outside the allowed range (0, 100] Hz")
    tau = 1.0 / (2.0 * np.pi * q_cutoff_hz)
    q_den = np.array([1.0])
    for _ in range(order):
        q_den = np.polymul(q_den, [tau, 1.0])
    s = shaft or ShaftParams()
    meas_num = np.polymul(den, [s.inertia_kgm2, s.friction_nms_per_rad]) if kind == "unmeasured" else den
    meas_den = np.polymul(q_den, num)
    if len(np.trim_zeros(meas_num, "f")) > len(np.trim_zeros(meas_den, "f")):
        raise ConfigError("dob.q_order", "the filtered inverse is improper")
    return ObserverDesign(
        kind,
        order,
        q_cutoff_hz,
        required,
        (np.array([1.0]), q_den),
        (meas_num, meas_den),
        dropped,
        delay_s,
        (len(den) - 1, len(num) - 1),
        identified,
    )


class DisturbanceObserver:
    """Run an :class:`ObserverDesign` at ``dt_s`` (Tustin), on deviations from the start."""

    def __init__(self, design: ObserverDesign, dt_s: float) -> None:
        self.design = design
        self.dt_s = dt_s
        fs = 1.0 / dt_s
        self.throttle_discrete = DiscreteFilter(*signal.bilinear(*design.throttle_filter, fs=fs))
        self.measurement_discrete = DiscreteFilter(*signal.bilinear(*design.measurement_filter, fs=fs))
        self._delay = [0.0] * self.delay_samples
        self._head = 0

    @property
    def delay_samples(self) -> int:
        """The throttle path's dead time in samples of the observer's rate."""
        return max(round(self.design.delay_s / self.dt_s), 0)

    def _delayed(self, x: float) -> float:
        if not self._delay:
            return x
        y = self._delay[self._head]
        self._delay[self._head] = x
        self._head = (self._head + 1) % len(self._delay)
        return y

    def step(self, throttle_dev_deg: float, measurement_dev: float) -> float:
        """Throttle compensation [deg] from the applied throttle and speed [rad/s] or load [Nm] deviations."""
        if self.design.kind == "measured":
            return self.measurement_discrete.step(measurement_dev)
        return self.throttle_discrete.step(self._delayed(throttle_dev_deg)) - self.measurement_discrete.step(measurement_dev)


def combined_loop_response(
    plant_response: np.ndarray,
    controller_response: np.ndarray,
    designs: Sequence[tuple[ObserverDesign, float]],
    omega: np.ndarray,
) -> np.ndarray:
    """Equivalent controller C' with unmeasurable-load observers blended by weights, ``L = P C'``.

    Notes
    -----
    ``u = u_c + sum_j w_j (Q_j D_j u - Q_j P_j^-1 y)`` (``D_j`` the throttle-path delay) gives
    ``u = (C e - sum_j w_j Q_j P_j^-1 y) / (1 - sum_j w_j Q_j D_j)``, so with ``r = 0`` the loop is
    ``P (C + sum_j w_j Q_j P_j^-1) / (1 - sum_j w_j Q_j D_j)``; ``Q P^-1`` is the measurement
    filter (speed in rad/s) scaled to rpm.
    """
    s = 1j * omega
    num = np.asarray(controller_response, dtype=complex).copy()
    den = np.ones_like(num)
    for design, w in designs:
        q = np.polyval(design.throttle_filter[0], s) / np.polyval(design.throttle_filter[1], s)
        qpinv_rad = np.polyval(design.measurement_filter[0], s) / np.polyval(design.measurement_filter[1], s)
        num += w * qpinv_rad * np.pi / 30.0
        den -= w * q * np.exp(-s * design.delay_s)
    return num / den
