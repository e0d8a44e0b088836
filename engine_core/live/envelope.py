"""The engine's torque envelope at a speed: the range an n/T torque set-point may ask for."""

from __future__ import annotations

import functools

from engine_core.plant.bench import KernelTables, build_tables, engine_steady_state
from engine_core.plant.params import BenchParams, LimitParams, SensorParams

#: The throttle's full range [deg] (the plate's travel beyond which the map adds nothing is inside it).
FULL_THROTTLE_DEG = 90.0


def engine_torque_envelope_nm(params: BenchParams, speed_rpm: float) -> tuple[float, float]:
    """Steady-state engine torque [Nm] with the throttle closed and at full throttle, at ``speed_rpm``.

    The speed is rounded to 1 rpm, and each rounded speed's envelope computed once.
    """
    return _envelope(params, round(float(speed_rpm)))


@functools.lru_cache(maxsize=1024)
def _envelope(params: BenchParams, speed_rpm: int) -> tuple[float, float]:
    tables = _tables(params)
    lo = engine_steady_state(params, tables, 0.0, float(speed_rpm)).engine_torque_nm
    hi = engine_steady_state(params, tables, FULL_THROTTLE_DEG, float(speed_rpm)).engine_torque_nm
    return float(lo), float(hi)


@functools.lru_cache(maxsize=8)
def _tables(params: BenchParams) -> KernelTables:
    return build_tables(params, LimitParams(), SensorParams())
