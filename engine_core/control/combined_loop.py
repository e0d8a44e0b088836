"""Robustness of the combined loop PID + disturbance observer, at and between scheduling points.

The observer changes the loop (paper Eq. 26 is a feedback of the measured speed), so the
PID's own margins say nothing about it.  With the observers blended by the schedule's
weights ``w_j`` the throttle is ``u = C e + sum_j w_j (Q_j D_j u - Q_j P_j^-1 y)``, i.e. the
equivalent controller ``C' = (C + sum_j w_j Q_j P_j^-1) / (1 - sum_j w_j Q_j D_j)``.

* **Ms** from the loop's frequency response ``P C'`` (as :func:`~engine_core.control.loop.analyse_loop`);
* **stability** from the closed-loop poles of the sampled loop at the model's rate: the PID
  and the observer filters Tustin-discretised, each throttle-path delay ``D_j`` an exact
  ``z^-n`` (the same sampled-loop convention as the PID's poles).

Between scheduling points the plant has no identified model, so the interpolated controller
at each grid throttle is checked on the models of both neighbouring points (a frozen-plant
check: the controller of an operating point against each plant it may meet there).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import signal

from engine_core.control.disturbance_observer import ObserverDesign, combined_loop_response
from engine_core.control.gain_schedule import GainSchedule
from engine_core.control.loop import SpeedLoopPlant, finite_or_none, pid_response
from engine_core.control.pid import PIDGains

#: Interior throttles checked per segment between two scheduling points (fractions of the segment).
GRID_FRACTIONS = (0.25, 0.5, 0.75)


@dataclass(frozen=True)
class CombinedLoopCheck:
    """Ms and stability of PID + observer at one controller throttle on one point's model."""

    throttle_deg: float
    model_throttle_deg: float
    ms: float
    stable: bool
    largest_pole_abs: float
    on_grid: bool
    flagged: bool

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (an unstable loop's infinite Ms as ``null``)."""
        return {**self.__dict__, "ms": finite_or_none(self.ms)}


Ss = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _tustin(num: np.ndarray, den: np.ndarray, dt_s: float) -> Ss:
    num = np.trim_zeros(np.asarray(num, dtype=float), "f")  # exact leading zeros: scipy would warn and drop them
    a, b, c, d = signal.tf2ss(num if num.size else [0.0], den)
    ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, d), dt_s, method="bilinear")
    return ad, bd, cd, dd


def _delay(n: int) -> Ss:
    """``z^-n`` as a shift register."""
    a = np.eye(n, k=-1)
    b = np.zeros((n, 1))
    b[0, 0] = 1.0
    c = np.zeros((1, n))
    c[0, -1] = 1.0
    return a, b, c, np.zeros((1, 1))


def _series(first: Ss, second: Ss) -> Ss:
    a1, b1, c1, d1 = first
    a2, b2, c2, d2 = second
    n1, n2 = a1.shape[0], a2.shape[0]
    a = np.block([[a1, np.zeros((n1, n2))], [b2 @ c1, a2]])
    return a, np.vstack([b1, b2 @ d1]), np.hstack([d2 @ c1, c2]), d2 @ d1


def _parallel(blocks: Sequence[tuple[Ss, float]]) -> Ss:
    a = _block_diag([blk[0] for blk, _ in blocks])
    b = np.vstack([blk[1] for blk, _ in blocks])
    c = np.hstack([w * blk[2] for blk, w in blocks])
    d = sum((w * blk[3] for blk, w in blocks), np.zeros((1, 1)))
    return a, b, c, d


def _block_diag(mats: Sequence[np.ndarray]) -> np.ndarray:
    n = sum(m.shape[0] for m in mats)
    out = np.zeros((n, n))
    k = 0
    for m in mats:
        out[k : k + m.shape[0], k : k + m.shape[0]] = m
        k += m.shape[0]
    return out


def closed_loop_matrix(plant: Ss, gains: PIDGains, observers: Sequence[tuple[ObserverDesign, float]], dt_s: float) -> np.ndarray:
    """State matrix of the sampled loop ``u = H e + G u``, ``e = -y``, ``y = P u`` (module docstring).

    ``H = C + sum_j w_j Q_j P_j^-1`` (the PID and measurement filters, rpm in), ``G = sum_j w_j Q_j D_j``.
    """
    h_blocks: list[tuple[Ss, float]] = [(_tustin(*_pid_polys(gains), dt_s), 1.0)]
    g_blocks: list[tuple[Ss, float]] = []
    for design, w in observers:
        h_blocks.append((_tustin(*design.measurement_filter, dt_s), w * np.pi / 30.0))
        q = _tustin(*design.throttle_filter, dt_s)
        n = max(round(design.delay_s / dt_s), 0)
        g_blocks.append((_series(_delay(n), q) if n else q, w))
    ah, bh, ch, dh = _parallel(h_blocks)
    ap, bp, cp, dp = plant
    if g_blocks:
        ag, bg, cg, dg = _parallel(g_blocks)
    else:
        ag, bg, cg, dg = np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.zeros((1, 1))
    np_, nh, ng = ap.shape[0], ah.shape[0], ag.shape[0]
    # u = (Ch xh - Dh Cp xp + Cg xg) / (1 + Dh Dp - Dg): the algebraic loop solved once.
    k = 1.0 / (1.0 + (dh @ dp).item() - dg.item())
    u_row = k * np.hstack([-dh @ cp, ch, cg])  # u = u_row @ x
    e_row = -(np.hstack([cp, np.zeros((1, nh + ng))]) + dp @ u_row)  # e = -y
    a = np.zeros((np_ + nh + ng, np_ + nh + ng))
    a[:np_, :np_] = ap
    a[:np_] += bp @ u_row
    a[np_ : np_ + nh, np_ : np_ + nh] = ah
    a[np_ : np_ + nh] += bh @ e_row
    a[np_ + nh :, np_ + nh :] = ag
    a[np_ + nh :] += bg @ u_row
    return a


def _pid_polys(gains: PIDGains) -> tuple[np.ndarray, np.ndarray]:
    """``C(s)`` as numerator / denominator: ``(kp s (1 + tf s) + ki (1 + tf s) + kd s^2) / (s (1 + tf s))``."""
    kp, ki, kd, tf = gains.kp_deg_per_rpm, gains.ki_deg_per_rpm_s, gains.kd_deg_s_per_rpm, gains.derivative_filter_s
    num = np.polyadd(np.polyadd(np.polymul([kp, 0.0], [tf, 1.0]), np.polymul([ki], [tf, 1.0])), [kd, 0.0, 0.0])
    return num, np.polymul([1.0, 0.0], [tf, 1.0])


@functools.lru_cache(maxsize=64)
def _plant_ss(plant: SpeedLoopPlant) -> Ss:
    sys = plant.system()
    return np.asarray(sys.A), np.asarray(sys.B), np.asarray(sys.C), np.asarray(sys.D)


@functools.lru_cache(maxsize=64)
def _check_grid(plant: SpeedLoopPlant) -> tuple[np.ndarray, np.ndarray]:
    """The default check grid [rad/s] and the plant's response on it, read-only.

    A design checks each point's plant up to 17 times (three controllers, at and between the points).
    """
    w = np.geomspace(1e-2, plant.max_frequency_rad_s, 3000)
    p = plant.response(w)
    w.setflags(write=False)
    p.setflags(write=False)
    return w, p


def check_point(
    plant: SpeedLoopPlant,
    gains: PIDGains,
    observers: Sequence[tuple[ObserverDesign, float]],
    *,
    throttle_deg: float,
    model_throttle_deg: float,
    ms_bound: float,
    on_grid: bool,
    omega: np.ndarray | None = None,
) -> CombinedLoopCheck:
    """Ms and closed-loop stability of the combined loop on ``plant`` (a point's identified model)."""
    w, p = _check_grid(plant) if omega is None else (omega, plant.response(omega))
    c_eq = pid_response(gains, w)
    if observers:
        c_eq = combined_loop_response(p, c_eq, observers, w)
    ms = float(np.max(1.0 / np.abs(1.0 + p * c_eq)))
    poles = np.linalg.eigvals(closed_loop_matrix(_plant_ss(plant), gains, observers, float(plant.engine.dt)))
    largest = float(np.max(np.abs(poles))) if poles.size else 0.0
    stable = bool(largest < 1.0) and bool(np.isfinite(ms))
    if not stable:
        ms = math.inf  # an unstable loop has no sensitivity peak (see LoopReport)
    return CombinedLoopCheck(throttle_deg, model_throttle_deg, ms, stable, largest, on_grid, bool(not stable or ms > ms_bound))


def check_schedule(
    plants: Sequence[SpeedLoopPlant],
    schedule: GainSchedule,
    observers: Sequence[ObserverDesign] | None,
    *,
    ms_bound: float,
    grid_fractions: Sequence[float] = GRID_FRACTIONS,
) -> tuple[CombinedLoopCheck, ...]:
    """Check the scheduled loop at every scheduling point and on the interpolated grid between them.

    ``observers`` are the per-point observer designs blended with the schedule's weights (one
    design repeated for a single-model observer), or None for the PID alone.
    """
    x = schedule.throttle_deg
    out: list[CombinedLoopCheck] = []

    def obs_at(throttle: float) -> list[tuple[ObserverDesign, float]]:
        if not observers:
            return []
        wts = schedule.weights(throttle) if len(observers) > 1 else [1.0]
        return [(o, wt) for o, wt in zip(observers, wts, strict=True) if wt > 0.0]

    for j, a in enumerate(x):
        out.append(
            check_point(
                plants[j], schedule.gains_at(a), obs_at(a), throttle_deg=a, model_throttle_deg=a, ms_bound=ms_bound, on_grid=True
            )
        )
        if j + 1 < len(x):
            for f in grid_fractions:
                t = a + f * (x[j + 1] - a)
                for k in (j, j + 1):
                    out.append(
                        check_point(
                            plants[k],
                            schedule.gains_at(t),
                            obs_at(t),
                            throttle_deg=t,
                            model_throttle_deg=x[k],
                            ms_bound=ms_bound,
                            on_grid=False,
                        )
                    )
    return tuple(out)
