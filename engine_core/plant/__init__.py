"""Bench plant: mean-value engine, DC-motor dynamometer, shaft, dyno PI, limits, sensors."""

from engine_core.plant.bench import CONTROL_PERIOD_S, Bench, OperatingPoint, engine_steady_state
from engine_core.plant.layout import CHANNEL_UNITS, CHANNELS
from engine_core.plant.params import (
    BenchParams,
    DynoControllerParams,
    DynoParams,
    EngineParams,
    LimitParams,
    SensorParams,
    ShaftParams,
)

__all__ = [
    "CHANNELS",
    "CHANNEL_UNITS",
    "CONTROL_PERIOD_S",
    "Bench",
    "BenchParams",
    "DynoControllerParams",
    "DynoParams",
    "EngineParams",
    "LimitParams",
    "OperatingPoint",
    "SensorParams",
    "ShaftParams",
    "engine_steady_state",
]
