"""The engine's torque envelope at a speed, and the throttle a dyno holding that speed can absorb.

The first bounds an n/T torque set-point, the second the throttle of n/α.
"""

from __future__ import annotations

import functools
import math

import scipy.optimize

from engine_core.plant.bench import KernelTables, build_tables, engine_steady_state
from engine_core.plant.params import BenchParams, LimitParams, SensorParams
from engine_core.units import RPM_PER_RAD_S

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


def throttle_ceiling_deg(params: BenchParams, speed_rpm: float, absorb_nm: float, max_deg: float) -> float:
    """Largest throttle [deg] up to ``max_deg`` whose steady-state engine torque at ``speed_rpm`` the dyno absorbs.

    In steady state at a held speed the dyno absorbs the engine's torque less the shaft's
    friction, ``T_e(alpha, n) - B w``; the ceiling is where that reaches ``absorb_nm`` (0 when
    even the closed throttle gives more).  ``T_e`` rises with the throttle, so the root is
    unique; it is rounded down to 0.01 deg.  Speed and torque are rounded to 1 rpm and
    0.1 Nm, and each rounded pair's ceiling computed once.
    """
    return _ceiling(params, round(float(speed_rpm)), round(float(absorb_nm), 1), float(max_deg))


@functools.lru_cache(maxsize=4096)
def _ceiling(params: BenchParams, speed_rpm: int, absorb_nm: float, max_deg: float) -> float:
    tables = _tables(params)
    friction_nm = params.shaft.friction_nms_per_rad * speed_rpm / RPM_PER_RAD_S

    def excess_nm(throttle_deg: float) -> float:
        return engine_steady_state(params, tables, throttle_deg, float(speed_rpm)).engine_torque_nm - friction_nm - absorb_nm

    if excess_nm(max_deg) <= 0.0:
        return max_deg
    if excess_nm(0.0) >= 0.0:
        return 0.0
    root = float(scipy.optimize.brentq(excess_nm, 0.0, max_deg, xtol=1e-4))
    return math.floor(root * 100.0) / 100.0


@functools.lru_cache(maxsize=8)
def _tables(params: BenchParams) -> KernelTables:
    return build_tables(params, LimitParams(), SensorParams())
