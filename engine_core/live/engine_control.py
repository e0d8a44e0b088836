"""The engine's closed-loop modes of a live session: torque control (n/T) and speed control (T/n).

:class:`EngineControl` is designed once, at session start, from the start document's
``engine_control``: the cruise design on the scheduling points' models (the model quality
gate applies) and the torque PI tuned on one point's SS model by the cruise PIDs' rule.  At
every switch into a closed-loop mode the session asks it for a fresh controller started from
the present throttle and operating point, so the throttle command does not jump:

* :class:`TorqueHold` (n/T, the paper's Fig. 15 loop): the validation loop's torque PI at the
  model's rate on the torque of the previous control instant, its command held in between;
  its integral starts at zero around the present throttle;
* :class:`SpeedHold` (T/n): the cruise controller (fixed PID, gain-scheduled, GS + DOB, or the
  schedule with the tuner's saved gains); its velocity-form PID starts at the present throttle
  and its observers at the present operating point.

Both are called once per 1 ms period with the previous sample and the present (ramped) set-point.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass

import numpy as np

from engine_core.config import EngineControlConfig, LiveConfig
from engine_core.control.cruise import CruiseDesign, design_cruise
from engine_core.control.cruise_controller import CruiseController
from engine_core.control.validation import TorquePI, TorquePIState, tune_torque_pi
from engine_core.plant import layout as L
from engine_core.plant.params import BenchParams
from engine_core.stored_models import stored_scheduling_models

#: The bench's control period [s].
CONTROL_DT_S = 1e-3
#: The cruise controller kind of each T/n speed-controller choice (``tuned``: the schedule with the saved gains).
SPEED_KINDS = {
    "fixed_pid": "fixed_pid",
    "gain_scheduled": "gain_scheduled",
    "gain_scheduled_dob": "gain_scheduled_dob",
    "tuned": "gain_scheduled",
}


@dataclass(frozen=True)
class EngineControl:
    """The designed engine controllers of a session and the engine's torque envelope."""

    config: EngineControlConfig
    design: CruiseDesign
    torque_pi: TorquePI
    torque_dt_s: float
    torque_point_deg: float
    params: BenchParams

    @classmethod
    def design_for(cls, config: LiveConfig) -> EngineControl:
        """Design on ``config.engine_control`` (its plant and noise are the session's).

        Raises :class:`~engine_core.errors.ModelQualityError` (a ``ConfigError``) naming the
        point, the model and the failed check when a model fails the quality gate.
        """
        if config.engine_control is None:
            raise ValueError("the session has no engine_control")
        key = json.dumps({"engine_control": config.engine_control.model_dump(mode="json"), "seed": config.seed}, sort_keys=True)
        return _designed(key)

    def torque_hold(self, throttle_deg: float) -> TorqueHold:
        """A torque controller taking over at the present throttle."""
        return TorqueHold(TorquePIState(self.torque_pi, throttle_deg, self.torque_dt_s), round(self.torque_dt_s / CONTROL_DT_S))

    def speed_hold(self, throttle_deg: float, speed_rpm: float, load_torque_nm: float) -> SpeedHold:
        """A speed controller taking over at the present throttle, speed and load."""
        kind = SPEED_KINDS[self.config.speed_controller]
        return SpeedHold(CruiseController(self.design, kind, speed_rpm, throttle_deg, load_torque_nm, CONTROL_DT_S))

    def describe(self) -> str:
        """The controllers as the event log names them."""
        pi = self.torque_pi
        gains = ""
        if self.config.speed_controller == "tuned":
            gains = (
                " ("
                + "; ".join(
                    f"{p.throttle_deg:g} deg: kp {p.gains.kp_deg_per_rpm:.4g}, ki {p.gains.ki_deg_per_rpm_s:.4g}, "
                    f"kd {p.gains.kd_deg_s_per_rpm:.4g}"
                    for p in self.design.points
                )
                + ")"
            )
        return (
            f"speed control {self.config.speed_controller}{gains} at {self.config.speed_rpm:g} rpm design speed; torque PI "
            f"kp {pi.kp_deg_per_nm:.4g} deg/Nm, ki {pi.ki_deg_per_nm_s:.4g} deg/(Nm s) (Ms {pi.ms:.2f}, "
            f"tuned on the {self.torque_point_deg:g} deg SS model at {1.0 / self.torque_dt_s:g} Hz)"
        )


@functools.lru_cache(maxsize=8)
def _designed(key: str) -> EngineControl:
    """The design of one (engine control, seed).

    Deterministic and immutable, so sessions started alike (a rerun, a batch sequence after
    its live twin) share it.
    """
    doc = json.loads(key)
    design_cfg = EngineControlConfig.model_validate(doc["engine_control"])
    design = design_cruise(design_cfg, seed=doc["seed"], identified=stored_scheduling_models(design_cfg))
    point = min(design.points, key=lambda p: abs(p.throttle_deg - design_cfg.fixed_throttle_deg))
    pi = tune_torque_pi(point.ss_model, design_cfg.torque_ms_max)
    return EngineControl(design_cfg, design, pi, float(point.ss_model.dt_s), point.throttle_deg, design_cfg.plant.to_params())


class TorqueHold:
    """n/T: the torque PI every ``every`` periods on the torque one control period back, held in between."""

    def __init__(self, state: TorquePIState, every: int) -> None:
        self.state = state
        self.every = max(every, 1)
        self._k = 0
        self._held = state.u0
        self._torque: list[float] = []

    def __call__(self, previous: np.ndarray, reference_nm: float) -> float:
        """Throttle [deg] from the previous sample and the torque set-point [Nm]."""
        if not math.isnan(previous[L.O_TIME]):
            self._torque.append(float(previous[L.O_TORQUE]))
            del self._torque[: -self.every]
        if self._k > 0 and self._k % self.every == 0 and len(self._torque) == self.every:
            # the torque at the previous control instant, as the validation loops use
            self._held = self.state.step(reference_nm - self._torque[0])
        self._k += 1
        return self._held


class SpeedHold:
    """T/n: the cruise controller with its reference set each period."""

    def __init__(self, controller: CruiseController) -> None:
        self.controller = controller

    def __call__(self, previous: np.ndarray, reference_rpm: float) -> float:
        """Throttle [deg] from the previous sample and the speed set-point [rpm]."""
        self.controller.reference_rpm = reference_rpm
        return self.controller(0.0, previous)
