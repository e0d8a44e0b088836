"""PID tuning for load-disturbance rejection under a robustness bound.

Criterion (MIGO, Åström & Hägglund): maximise the integral gain ``ki`` subject to the
sensitivity peak ``Ms <= ms_max``.  For a unit load step the integrated error is
``IE = 1/ki`` (equal to the IAE when the response does not overshoot), so this
minimises the load-step error for the robustness asked for.  For fixed ``(kp, kd)``
the largest admissible ``ki`` follows in closed form at every frequency from
``|1 + L(j w)| >= 1/Ms``, a quadratic in ``ki``; a grid over ``(kp, kd)`` then costs a
few vectorised evaluations instead of a Nelder-Mead over a frequency grid.  The winner
is checked for closed-loop stability with python-control.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine_core.control.loop import LoopPlant, LoopReport, analyse_pid, closed_loop_poles
from engine_core.control.pid import PIDGains
from engine_core.errors import ConfigError

#: Derivative filter ``Tf = Td / N`` with the textbook N = 10 (Åström & Hägglund): the
#: derivative acts up to a decade above 1/Td and its high-frequency gain is capped at N kp.
DERIVATIVE_FILTER_N = 10.0
#: Floor of Tf [s]: two periods of the 1 kHz control loop, below which the filter is not resolved.
MIN_DERIVATIVE_FILTER_S = 2e-3
#: Gain grid relative to the plant's gain at crossover, ``kp |P| in [1e-3, 3]`` and
#: ``kd |P| in [1e-3, 0.3] s``: a loop gain of 3 at the crossover band is already far past
#: Ms = 4, the largest bound allowed, so the optimum always lies inside.
KP_SPAN = (1e-3, 3.0)
KD_SPAN_S = (1e-3, 0.3)
#: Candidates re-checked on the fine grid, best first; the first stable one that meets the
#: bound wins (the coarse grid's ranking is right to within a few candidates).
N_CANDIDATES = 60
#: Slack of the final Ms check on the fine grid (0.1 %): the integral gain is already 0.1 % below the
#: largest one meeting the bound on that grid, so a loop over it by more than this is a real violation,
#: not the grid's sampling of the peak.
MS_CHECK_TOLERANCE = 1.001


#: Points of the fine grid the winner's Ms is checked and reported on.
FINE_GRID_POINTS = 4000


def fine_grid(plant: LoopPlant) -> np.ndarray:
    """The fine analysis grid [rad/s] tuned loops are reported on (hand-set gains use it too, for equal figures)."""
    omega = plant.grid()
    return np.geomspace(omega[0], omega[-1], FINE_GRID_POINTS)


@dataclass(frozen=True)
class TuningResult:
    """Tuned gains with their loop report."""

    gains: PIDGains
    report: LoopReport


def _max_ki(p: np.ndarray, omega: np.ndarray, kp: np.ndarray, kd: np.ndarray, tf_s: np.ndarray, r: float) -> np.ndarray:
    """Largest ki keeping |1 + L| >= r on the grid, for arrays of (kp, kd, tf); 0 if none."""
    s = 1j * omega[None, :]
    a = 1.0 + p[None, :] * (kp[:, None] + kd[:, None] * s / (1.0 + tf_s[:, None] * s))
    b = p[None, :] / s
    bb = np.abs(b) ** 2
    ab = np.real(a * np.conj(b))
    c = np.abs(a) ** 2 - r * r
    disc = ab * ab - bb * c
    k1 = np.where(disc >= 0.0, (-ab - np.sqrt(np.maximum(disc, 0.0))) / bb, np.inf)
    limit = np.where(k1 > 0.0, k1, np.inf)
    ki = np.min(limit, axis=1)
    ki[np.any(c < 0.0, axis=1)] = 0.0  # |1 + L| < r already without integral action
    return ki


def tune_pid(
    plant: LoopPlant,
    *,
    ms_max: float = 1.5,
    derivative: bool = True,
    n_grid: int = 48,
) -> TuningResult:
    """Tune a PID (or PI with ``derivative=False``) for load rejection with ``Ms <= ms_max``."""
    if not 1.05 <= ms_max <= 4.0:
        raise ConfigError("ms_max", f"{ms_max:g} is outside the allowed range 1.05 to 4")
    omega = plant.grid()
    p = plant.response(omega)
    # Scale the grid by the plant's gain where the loop will cross over (~1-30 rad/s).
    p_mid = float(np.median(np.abs(p[(omega > 1.0) & (omega < 30.0)])))
    kp_axis = np.geomspace(*KP_SPAN, n_grid) / p_mid
    kd_axis = np.concatenate(([0.0], np.geomspace(*KD_SPAN_S, n_grid // 2) / p_mid)) if derivative else np.array([0.0])
    kp, kd = (x.ravel() for x in np.meshgrid(kp_axis, kd_axis))
    tf_s = np.maximum(kd / np.maximum(kp, 1e-12) / DERIVATIVE_FILTER_N, MIN_DERIVATIVE_FILTER_S)
    r = 1.0 / ms_max
    ki_all = _max_ki(p, omega, kp, kd, tf_s, r)
    order = np.argsort(-ki_all)
    fine = fine_grid(plant)
    p_fine = plant.response(fine)
    for j in order[:N_CANDIDATES]:
        if ki_all[j] <= 0.0:
            break
        ki = float(_max_ki(p_fine, fine, kp[j : j + 1], kd[j : j + 1], tf_s[j : j + 1], r)[0]) * 0.999
        if not np.isfinite(ki) or ki <= 0.0:
            continue
        gains = PIDGains(float(kp[j]), ki, float(kd[j]), float(tf_s[j]))
        if closed_loop_poles(plant, gains)[1]:
            report = analyse_pid(plant, gains, fine)
            if report.ms <= ms_max * MS_CHECK_TOLERANCE:
                return TuningResult(gains, report)
    raise ConfigError("ms_max", f"no stabilising PID meets Ms <= {ms_max:g} for this model")
