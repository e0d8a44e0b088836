"""Control: throttle PID, tuning under a robustness bound, gain scheduling, disturbance
observer, closed-loop validation and cruise control (paper §5-7)."""

from engine_core.control.cruise import CruiseController, CruiseDesign, cruise_metrics, design_cruise, simulate_cruise
from engine_core.control.disturbance_observer import DisturbanceObserver, ObserverDesign, design_observer
from engine_core.control.gain_schedule import GainSchedule
from engine_core.control.loop import LoopReport, SpeedLoopPlant, analyse_pid
from engine_core.control.pid import ActuatorLimits, PIDGains, VelocityPID
from engine_core.control.tuning import TuningResult, tune_pid
from engine_core.control.validation import TorquePI, validate_models

__all__ = [
    "ActuatorLimits",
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
    "cruise_metrics",
    "design_cruise",
    "design_observer",
    "simulate_cruise",
    "tune_pid",
    "validate_models",
]
