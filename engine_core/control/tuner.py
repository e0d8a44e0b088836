"""Interactive PID tuning of one scheduling point (what MATLAB's PID Tuner gives).

One robustness knob, the sensitivity-peak target ``Ms``: a lower target gives a slower,
more robust loop, a higher one a faster, less robust loop (the PID is retuned by
:func:`~engine_core.control.tuning.tune_pid`, or hand-set gains are analysed as given).
Everything is computed on the point's identified SS model with the shaft (Eq. 4), the
model's input delay and the controllers' speed filter, sampled at the model's rate:

* **reference step**: ``r -> w`` with the PID as implemented (proportional and integral
  on the error, derivative on the measurement): ``P C_PI / (1 + P C F)``;
* **load step**: ``T_load -> w`` = ``-G_sys / (1 + G_sys G_eng C F)``, and the throttle it takes;
* the **margins, Ms** and the **loop Bode** ``L = G_eng G_sys F C``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import control as ct
import numpy as np

from engine_core.config import PointGains, ShaftParamsConfig
from engine_core.control.loop import RAD_S_TO_RPM, LoopReport, SpeedLoopPlant, analyse_pid, pid_response
from engine_core.control.model_gate import require_design_quality
from engine_core.control.pid import PIDGains
from engine_core.control.tuning import fine_grid, tune_pid
from engine_core.identification.base import IdentifiedModel, model_from_dict
from engine_core.plant.params import ShaftParams

#: Shortest horizon of the step responses shown [s] (and the horizon of an unstable loop's).
HORIZON_S = 3.0
#: Longest horizon simulated [s]: a loop tuned to Ms 1.05 settles within it.
MAX_HORIZON_S = 30.0
#: A response has settled once it stays within this share of its largest excursion (2 %, the usual
#: settling band); the horizon shown is 1.5 times the later of the two settling times.
SETTLED_FRACTION = 0.02


def _settled_s(t: np.ndarray, deviation: np.ndarray) -> float:
    """The last time ``|deviation|`` exceeds :data:`SETTLED_FRACTION` of its peak (0 if it never does)."""
    a = np.abs(deviation)
    outside = np.flatnonzero(a > SETTLED_FRACTION * a.max()) if a.size and a.max() > 0 else np.zeros(0, dtype=int)
    return float(t[outside[-1]]) if outside.size else 0.0


@dataclass(frozen=True)
class TunerResult:
    """Gains, robustness and responses of one tuning of one point."""

    gains: PIDGains
    report: LoopReport
    ms_target: float | None  # None: hand-set gains
    time_s: tuple[float, ...]
    reference_speed_rpm: tuple[float, ...]  # response to a 1 rpm reference step
    load_speed_rpm: tuple[float, ...]  # speed deviation after a load step of ``load_step_nm``
    load_throttle_deg: tuple[float, ...]  # the throttle deviation it takes
    load_step_nm: float
    frequency_hz: tuple[float, ...]
    loop_magnitude_db: tuple[float, ...]
    loop_phase_deg: tuple[float, ...]


def _rounded(x: np.ndarray, decimals: int) -> tuple[float, ...]:
    """JSON-sized rounding."""
    return tuple(float(v) for v in np.round(np.asarray(x, dtype=float), decimals).ravel())


def _pid_d(gains: PIDGains, dt_s: float, derivative: bool = True) -> ct.StateSpace:
    s = ct.tf("s")
    c = gains.kp_deg_per_rpm + gains.ki_deg_per_rpm_s / s
    if derivative:
        c = c + gains.kd_deg_s_per_rpm * s / (1 + gains.derivative_filter_s * s)
    return ct.sample_system(ct.ss(c), dt_s, method="tustin")


def tune_point(
    model: IdentifiedModel,
    *,
    ms_target: float | None = 1.5,
    gains: PIDGains | None = None,
    shaft: ShaftParams | None = None,
    speed_filter_hz: float = 40.0,
    derivative: bool = True,
    load_step_nm: float = 10.0,
) -> TunerResult:
    """Tune (``ms_target``) or analyse (``gains``) the PID of one point on its SS ``model``."""
    plant = SpeedLoopPlant.from_model(model, shaft, speed_filter_hz)
    if gains is None:
        tuned = tune_pid(plant, ms_max=float(ms_target if ms_target is not None else 1.5), derivative=derivative)
        gains, report = tuned.gains, tuned.report
    else:
        report, ms_target = analyse_pid(plant, gains, fine_grid(plant)), None
    dt = float(plant.engine.dt)
    sh = plant.shaft
    # State space before sampling: sampling a transfer function goes through scipy's
    # normalize, which warns on the leading zeros of a strictly proper numerator.
    g_sys = ct.sample_system(ct.ss(ct.tf([RAD_S_TO_RPM], [sh.inertia_kgm2, sh.friction_nms_per_rad])), dt, method="zoh")
    f = ct.sample_system(ct.ss(ct.tf([1.0], [1.0 / (2.0 * np.pi * speed_filter_hz), 1.0])), dt, method="zoh")
    g_eng = plant.engine
    c = _pid_d(gains, dt)
    p = ct.series(g_eng, g_sys)
    ref = ct.series(_pid_d(gains, dt, derivative=False), ct.feedback(p, ct.series(f, c)))
    load = -ct.feedback(g_sys, ct.series(f, c, g_eng))
    # the horizon follows the response: a slow, robust tuning is shown until it has settled
    n = round((MAX_HORIZON_S if report.stable else HORIZON_S) / dt)
    t = np.arange(n) * dt
    y_ref = np.asarray(ct.forced_response(ref, T=t, U=np.ones(n)).outputs).ravel()
    y_load = np.asarray(ct.forced_response(load, T=t, U=np.full(n, load_step_nm)).outputs).ravel()
    if report.stable:
        horizon_s = min(MAX_HORIZON_S, max(HORIZON_S, 1.5 * max(_settled_s(t, y_ref - 1.0), _settled_s(t, y_load))))
        n = min(n, round(horizon_s / dt))
        t, y_ref, y_load = t[:n], y_ref[:n], y_load[:n]
    u_load = -np.asarray(ct.forced_response(ct.series(f, c), T=t, U=y_load).outputs).ravel()
    w = np.geomspace(1e-1, plant.max_frequency_rad_s, 200)
    loop = plant.response(w) * pid_response(gains, w)
    r = _rounded
    return TunerResult(
        gains,
        report,
        ms_target,
        r(t, 4),
        r(y_ref, 5),
        r(y_load, 4),
        r(u_load, 5),
        load_step_nm,
        r(w / (2 * np.pi), 5),
        r(20 * np.log10(np.abs(loop)), 3),
        r(np.degrees(np.unwrap(np.angle(loop))), 2),
    )


def tune_stored_model(
    model_doc: Mapping[str, Any],
    *,
    ms_target: float = 1.5,
    gains: PointGains | None = None,
    shaft: ShaftParamsConfig | None = None,
    speed_filter_hz: float = 40.0,
    derivative: bool = True,
    load_step_nm: float = 10.0,
    speed_rpm: float | None = None,
    source: str = "a stored model",
) -> TunerResult:
    """:func:`tune_point` on a stored SS model document (``IdentifiedModel.to_dict()``), from config types.

    The model must pass the design quality gate (:mod:`engine_core.control.model_gate`) for
    ``ms_target``, as a cruise run's models must: :class:`ModelQualityError` (field ``model_id``)
    otherwise.  A tuning on a model the gate refuses would show a stable loop with the target Ms
    for a plant the model does not describe.
    """
    model = model_from_dict(model_doc)
    require_design_quality(
        model,
        method="ss",
        point_deg=float(model_doc["u_offset"]),
        speed_rpm=float("nan") if speed_rpm is None else speed_rpm,
        ms_max=ms_target,
        field="model_id",
        source=source,
    )
    pid = (
        None
        if gains is None
        else PIDGains(gains.kp_deg_per_rpm, gains.ki_deg_per_rpm_s, gains.kd_deg_s_per_rpm, gains.derivative_filter_s)
    )
    return tune_point(
        model,
        ms_target=ms_target if pid is None else None,
        gains=pid,
        shaft=ShaftParams(**(shaft or ShaftParamsConfig()).model_dump()),
        speed_filter_hz=speed_filter_hz,
        derivative=derivative,
        load_step_nm=load_step_nm,
    )
