"""Closed-loop validation of identified models in a torque loop (paper §5, Fig. 15).

The dyno holds the speed; a torque PI drives the throttle from the torque error.  The
loop runs once with the engine (the bench at 1 kHz) and once with each identified model
in its place (in absolute units through the model's operating point).  In both loops the
PI runs at the model's rate on the torque of the previous control sample, its command
held between samples, so the loops differ only by the plant.  Each loop starts at the
operating point and settles to the first reference during a pre-roll that the RMSE
(Eq. 21) leaves out.

The PI is tuned on the SS model by the cruise PIDs' rule (largest ki under
``Ms <= ms_max``, :func:`~engine_core.control.tuning.tune_pid`) unless the config gives both
gains.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from engine_core.config import BenchConfig, ConstantThrottle, DynoConfig, InitialConfig, ValidationConfig
from engine_core.control.loop import TorqueLoopPlant
from engine_core.control.tuning import tune_pid
from engine_core.errors import ConfigError
from engine_core.identification.base import IdentifiedModel
from engine_core.plant import layout as L
from engine_core.simulation import simulate_bench

PRE_ROLL_S = 3.0
#: Torque reference sequences [(time after pre-roll s, torque Nm)], each held to the next.
SEQUENCES: dict[str, tuple[tuple[float, float], ...]] = {
    "full_range": ((0.0, 30.0), (3.0, 50.0), (6.0, 70.0), (9.0, 90.0), (12.0, 70.0), (15.0, 50.0), (18.0, 30.0), (21.0, 30.0)),
    "60_74_nm": ((0.0, 60.0), (2.0, 74.0), (6.0, 74.0)),
    "63_64_nm": ((0.0, 63.0), (2.0, 64.0), (6.0, 64.0)),
}


#: Oscillation test of a model loop in the second half of each held reference: its swing must
#: exceed all three of an absolute floor (twice the 0.25 Nm torque resolution of the
#: paper's smallest step, 63 -> 64 Nm), 5 % of the reference and 3x the engine loop's own swing.
OSC_FLOOR_NM = 0.5
OSC_RELATIVE = 0.05
OSC_ENGINE_FACTOR = 3.0
#: Throttle range of the torque PI [deg]: the plate's full travel in the engine map.
THROTTLE_MAX_DEG = 74.0


@dataclass(frozen=True)
class TorquePI:
    """Throttle = u0 + kp e + ki integral(e), e = T_ref - T [Nm], clamped to 0-74 deg.

    ``ms`` is the loop's sensitivity peak on the model it was tuned on (None if hand-set).
    """

    kp_deg_per_nm: float
    ki_deg_per_nm_s: float
    source: str = "tuned"
    ms: float | None = None
    ms_max: float | None = None


def tune_torque_pi(model: IdentifiedModel, ms_max: float) -> TorquePI:
    """The torque PI tuned on ``model`` (a linear model with ``to_control()``) for ``Ms <= ms_max``."""
    res = tune_pid(TorqueLoopPlant(model.to_control()), ms_max=ms_max, derivative=False)  # type: ignore[attr-defined]
    # PIDGains names its units for the speed loop; here the error is in Nm.
    return TorquePI(res.gains.kp_deg_per_rpm, res.gains.ki_deg_per_rpm_s, "tuned", res.report.ms, ms_max)


def torque_pi_for(cfg: ValidationConfig, models: dict[str, IdentifiedModel]) -> TorquePI:
    """The config's hand-set PI, or one tuned on the SS model."""
    if cfg.kp_deg_per_nm is not None and cfg.ki_deg_per_nm_s is not None:
        return TorquePI(cfg.kp_deg_per_nm, cfg.ki_deg_per_nm_s, "hand-set")
    if "ss" not in models:
        raise ConfigError(
            "kp_deg_per_nm",
            "the torque PI is tuned on the SS model: validate an SS model too, or give kp_deg_per_nm and ki_deg_per_nm_s",
        )
    return tune_torque_pi(models["ss"], cfg.ms_max)


class TorquePIState:
    """The torque PI running at ``dt_s`` from the throttle ``u0`` [deg] (integral 0: a bumpless start).

    Anti-windup by conditional integration: the integral stops while the command is clamped.
    """

    def __init__(self, pi: TorquePI, u0: float, dt_s: float) -> None:
        self.pi, self.u0, self.dt = pi, u0, dt_s
        self.integral = 0.0

    def step(self, error_nm: float) -> float:
        """Throttle [deg] for the torque error ``error_nm`` = reference - measured [Nm]."""
        cand = self.integral + error_nm * self.dt
        u = self.u0 + self.pi.kp_deg_per_nm * error_nm + self.pi.ki_deg_per_nm_s * cand
        if 0.0 <= u <= THROTTLE_MAX_DEG:
            self.integral = cand
        return min(max(u, 0.0), THROTTLE_MAX_DEG)


def reference_signal(points: tuple[tuple[float, float], ...], time_s: np.ndarray) -> np.ndarray:
    """Piecewise-constant torque reference: the first value during the pre-roll, then each step."""
    ref = np.full(time_s.shape, points[0][1])
    for t, v in points:
        ref[time_s >= PRE_ROLL_S + t] = v
    return ref


def engine_loop(
    cfg: ValidationConfig, pi: TorquePI, u0: float, points: tuple[tuple[float, float], ...], seed: int, control_dt_s: float = 1e-3
) -> dict[str, np.ndarray]:
    """The torque loop with the engine itself (bench at 1 kHz, dyno holding the speed).

    The PI runs every ``control_dt_s`` (the model's rate) on the torque sampled one control
    period earlier and holds its command in between, exactly as :func:`model_loop` does.
    """
    duration = PRE_ROLL_S + points[-1][0]
    t = np.arange(round(duration * 1000)) * 1e-3
    ref = reference_signal(points, t)
    step = max(round(control_dt_s / 1e-3), 1)
    state = TorquePIState(pi, u0, step * 1e-3)
    torque_log = np.full(len(t), np.nan)
    held = [u0]

    def controller(time_s: float, previous: np.ndarray) -> float:
        k = round(time_s * 1000)
        if not math.isnan(previous[L.O_TIME]) and k >= 1:
            torque_log[k - 1] = float(previous[L.O_TORQUE])
        if k > 0 and k % step == 0:
            # The torque at the previous control instant, as the model loop's y[k-1].
            held[0] = state.step(ref[min(k, len(ref) - 1)] - torque_log[k - step])
        return held[0]

    bench = BenchConfig(
        kind="bench",
        duration_s=duration,
        seed=seed,
        plant=cfg.plant,
        noise=cfg.noise,
        initial=InitialConfig(throttle_deg=u0, speed_rpm=cfg.speed_rpm),
        dyno=DynoConfig(mode="speed", setpoint_rpm=cfg.speed_rpm),
        throttle=ConstantThrottle(value_deg=u0),
    )
    res = simulate_bench(bench, controller=controller)
    return {
        "time_s": res.channels["time_s"],
        "torque_nm": res.channels["engine_torque_nm"],
        "throttle_deg": res.channels["throttle_command_deg"],
        "reference_nm": ref[: len(res.channels["time_s"])],
    }


def model_loop(
    model: IdentifiedModel, pi: TorquePI, points: tuple[tuple[float, float], ...]
) -> tuple[np.ndarray, np.ndarray, bool]:
    """The torque loop with a model in the engine's place; returns torque, throttle, diverged."""
    dt = model.dt_s
    duration = PRE_ROLL_S + points[-1][0]
    n = round(duration / dt)
    t = np.arange(n) * dt
    ref = reference_signal(points, t)
    stepper = model.make_stepper()
    state = TorquePIState(pi, model.u_offset, dt)
    y = np.empty(n)
    u = np.empty(n)
    last = model.y_offset
    diverged = False
    for k in range(n):
        u[k] = state.step(ref[k] - last) if k else model.u_offset
        out = stepper.step(u[k] - model.u_offset) + model.y_offset
        if not math.isfinite(out) or abs(out) > 1e4:
            diverged = True
            y[k:], u[k:] = np.nan, np.nan
            break
        y[k] = last = out
    return y, u, diverged


def oscillates(
    time_s: np.ndarray, torque: np.ndarray, ref: np.ndarray, points: tuple[tuple[float, float], ...], engine_torque: np.ndarray
) -> bool:
    """True if, in the second half of any held reference, the loop swings far more than the engine's."""
    for (t0, v), (t1, _) in itertools.pairwise(points):
        lo, hi = PRE_ROLL_S + t0 + 0.5 * (t1 - t0), PRE_ROLL_S + t1
        m = (time_s >= lo) & (time_s < hi)
        if m.sum() < 4:
            continue
        swing, engine_swing = np.ptp(torque[m]), np.ptp(engine_torque[m])
        if swing > max(OSC_FLOOR_NM, OSC_RELATIVE * abs(v), OSC_ENGINE_FACTOR * engine_swing):
            return True
    return False


def validate_models(
    cfg: ValidationConfig,
    models: dict[str, IdentifiedModel],
    u0: float,
    *,
    should_cancel: Callable[[], bool] | None = None,
    validated: list[str] | None = None,
    progress: Callable[[float, str], None] | None = None,
) -> dict[str, Any] | None:
    """RMSE of each model's closed loop against the engine's, per sequence, plus overlay signals.

    ``validated`` names the models to run in the loop (default: all; the others, e.g. an SS
    model identified only to tune the PI on, are not validated).  Returns None when
    ``should_cancel`` (polled between loops) asks to stop.  ``progress`` gets the fraction of
    sequences done and the next one's name.
    """
    pi = torque_pi_for(cfg, models)
    models = {k: m for k, m in models.items() if validated is None or k in validated}
    rates = {round(m.dt_s, 9) for m in models.values()}
    if len(rates) != 1:
        raise ConfigError(
            "models",
            f"the models run at different rates ({', '.join(f'{r:g}' for r in sorted(rates))} s); "
            "the loops compare at one control rate",
        )
    control_dt = rates.pop()
    sequences: dict[str, tuple[tuple[float, float], ...]] = {name: SEQUENCES[name] for name in cfg.sequences}
    if cfg.user_steps:
        pts = tuple(sorted((float(t), float(v)) for t, v in cfg.user_steps))
        sequences["user"] = pts if len(pts) > 1 else (*pts, (pts[0][0] + 4.0, pts[0][1]))
    results: dict[str, Any] = {}
    overlays: dict[str, dict[str, np.ndarray]] = {}
    for j, (name, pts) in enumerate(sequences.items()):
        if should_cancel is not None and should_cancel():
            return None
        if progress is not None:
            progress(j / len(sequences), f"torque loops: {name} sequence")
        eng = engine_loop(cfg, pi, u0, pts, cfg.seed + j, control_dt)
        per: dict[str, Any] = {}
        ov: dict[str, np.ndarray] = {}
        for method, model in models.items():
            y, _u, diverged = model_loop(model, pi, pts)
            step = round(model.dt_s / 1e-3)
            n = min(len(y), len(eng["torque_nm"][::step]))
            t = eng["time_s"][::step][:n]
            e_y = eng["torque_nm"][::step][:n]
            keep = t >= PRE_ROLL_S
            rmse = float(np.sqrt(np.nanmean((e_y[keep] - y[:n][keep]) ** 2))) if not diverged else math.inf
            per[method] = {
                "rmse_nm": rmse,
                "diverged": diverged,
                "oscillating": diverged or oscillates(t, y[:n], eng["reference_nm"][::step][:n], pts, e_y),
            }
            ov[f"{method}_torque_nm"] = y[:n]
            ov.setdefault("time_s", t)
            ov.setdefault("engine_torque_nm", e_y)
            ov.setdefault("torque_reference_nm", eng["reference_nm"][::step][:n])
        results[name] = per
        overlays[name] = ov
    return {
        "rmse": results,
        "overlays": overlays,
        "pi": {
            "kp_deg_per_nm": pi.kp_deg_per_nm,
            "ki_deg_per_nm_s": pi.ki_deg_per_nm_s,
            "source": pi.source,
            "ms": pi.ms,
            "ms_max": pi.ms_max,
            "control_dt_s": control_dt,
        },
        "sequences": {k: [list(p) for p in v] for k, v in sequences.items()},
        "pre_roll_s": PRE_ROLL_S,
    }
