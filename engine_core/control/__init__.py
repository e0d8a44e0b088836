"""Control of the engine: PID, tuning, gain scheduling, the DOB, validation and cruise (paper §5-7).

Throttle PID, tuning under a robustness bound, gain scheduling, the disturbance observer,
closed-loop validation and cruise control.
"""

from engine_core.control.combined_loop import CombinedLoopCheck, check_schedule
from engine_core.control.cruise import CruiseDesign, design_cruise, simulate_cruise
from engine_core.control.cruise_controller import CruiseController
from engine_core.control.cruise_metrics import cruise_metrics, recovery
from engine_core.control.disturbance_observer import DisturbanceObserver, ObserverDesign, design_observer
from engine_core.control.gain_schedule import GainSchedule
from engine_core.control.loop import LoopReport, SpeedLoopPlant, analyse_pid
from engine_core.control.model_gate import check_model, fit_floor_percent
from engine_core.control.pid import ActuatorLimits, PIDGains, VelocityPID
from engine_core.control.tuning import TuningResult, tune_pid
from engine_core.control.validation import TorquePI, validate_models

__all__ = [
    "ActuatorLimits",
    "CombinedLoopCheck",
    "CruiseController",
    "CruiseDesign",
    "DisturbanceObserver",
    "GainSchedule",
    "LoopReport",
    "ObserverDesign",
    "PIDGains",
    "SpeedLoopPlant",
    "TorquePI",
    "TuningResult",
    "VelocityPID",
    "analyse_pid",
    "check_model",
    "check_schedule",
    "cruise_metrics",
    "design_cruise",
    "design_observer",
    "fit_floor_percent",
    "recovery",
    "simulate_cruise",
    "tune_pid",
    "validate_models",
]
