"""The engine's torque envelope at a speed, and the throttles and speeds a dyno holding the speed can take.

The engine's envelope bounds an n/T torque set-point.  In n/α the dyno holding the speed
must absorb the engine's steady-state torque (less the shaft's friction) when it brakes and
supply it when it motors; :func:`dyno_torque_range_nm` is how much it can, and from it come
the throttle's range at a speed (:func:`throttle_floor_deg`, :func:`throttle_ceiling_deg`) and
the speed set-point's range for a held throttle (:func:`speed_band_rpm`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import scipy.optimize

from engine_core.plant.bench import KernelTables, build_tables, engine_steady_state
from engine_core.plant.params import BenchParams, DynoParams, LimitParams, SensorParams
from engine_core.units import RPM_PER_RAD_S

#: The throttle's full range [deg] (the plate's travel beyond which the map adds nothing is inside it).
FULL_THROTTLE_DEG = 90.0
#: Below this speed [rpm] the mean-value model is outside its range (it gives 0 Nm at 0 rpm and
#: over 120 Nm at 50 rpm); a speed band reaching down to it starts at 0.
MODEL_MIN_SPEED_RPM = 300.0


@dataclass(frozen=True)
class DynoBound:
    """What a held demand may load the dyno with in steady state: its current [A] and armature voltage [V]."""

    current_a: float
    voltage_v: float


def dyno_torque_range_nm(dyno: DynoParams, speed_rpm: float, bound: DynoBound) -> tuple[float, float]:
    """Least and most steady torque [Nm] the dyno can absorb at ``speed_rpm`` within ``bound`` (negative: it motors).

    Its current ``i`` (positive motoring; it absorbs ``-Kt i``) is bounded by ``bound.current_a``
    and its armature voltage ``Ke w + R i`` by ``|Ke w + R i| <= bound.voltage_v`` (the bus, or
    less where the ``dyno_voltage`` limit trips below it).  Below the speed where the back-emf
    reaches that voltage it can motor; above it the back-emf drives at least
    ``(Ke w - V) / R`` into the bus, so the least it absorbs is positive (a minimum brake),
    and once that exceeds the current bound it can hold nothing steady: the least is then
    above the most (from about 4000 rpm with the default limits).
    """
    w = abs(float(speed_rpm)) / RPM_PER_RAD_S
    kt, ke, r = dyno.torque_constant_nm_per_a, dyno.back_emf_constant_v_per_rad_s, dyno.armature_resistance_ohm
    motor_a = min(bound.current_a, (bound.voltage_v - ke * w) / r)
    brake_a = min(bound.current_a, (bound.voltage_v + ke * w) / r)
    return -kt * motor_a, kt * brake_a


def _held_torque_nm(params: BenchParams, tables: KernelTables, throttle_deg: float, speed_rpm: float) -> float:
    """What the dyno holding ``speed_rpm`` must absorb in steady state [Nm]: engine torque less shaft friction."""
    friction_nm = params.shaft.friction_nms_per_rad * speed_rpm / RPM_PER_RAD_S
    return float(engine_steady_state(params, tables, throttle_deg, float(speed_rpm)).engine_torque_nm) - friction_nm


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

    def excess_nm(throttle_deg: float) -> float:
        return _held_torque_nm(params, tables, throttle_deg, speed_rpm) - absorb_nm

    if excess_nm(max_deg) <= 0.0:
        return max_deg
    if excess_nm(0.0) >= 0.0:
        return 0.0
    root = float(scipy.optimize.brentq(excess_nm, 0.0, max_deg, xtol=1e-4))
    return math.floor(root * 100.0) / 100.0


def throttle_floor_deg(params: BenchParams, speed_rpm: float, least_nm: float, max_deg: float) -> float:
    """Smallest throttle [deg] whose steady-state engine torque at ``speed_rpm`` the dyno can hold there.

    The dyno absorbs at least ``least_nm`` (:func:`dyno_torque_range_nm`: negative while it
    can motor, positive above the back-emf limit); the floor is where ``T_e(alpha, n) - B w``
    reaches it (0 when the closed throttle is already enough, ``max_deg`` when even wide
    open is not).  Rounded up to 0.01 deg; speed and torque rounded to 1 rpm and 0.1 Nm, each
    pair computed once.
    """
    return _floor(params, round(float(speed_rpm)), round(float(least_nm), 1), float(max_deg))


@functools.lru_cache(maxsize=4096)
def _floor(params: BenchParams, speed_rpm: int, least_nm: float, max_deg: float) -> float:
    tables = _tables(params)

    def margin_nm(throttle_deg: float) -> float:
        return _held_torque_nm(params, tables, throttle_deg, speed_rpm) - least_nm

    if margin_nm(0.0) >= 0.0:
        return 0.0
    if margin_nm(max_deg) <= 0.0:
        return max_deg
    root = float(scipy.optimize.brentq(margin_nm, 0.0, max_deg, xtol=1e-4))
    return math.ceil(root * 100.0) / 100.0


def speed_band_rpm(params: BenchParams, throttle_deg: float, bound: DynoBound, max_rpm: float) -> tuple[float, float]:
    """Speeds [rpm] from 0 to ``max_rpm`` at which the dyno can hold a throttle of ``throttle_deg`` steady.

    The dyno holding the speed must absorb ``T_e(alpha, n) - B w`` (within
    :func:`dyno_torque_range_nm` within ``bound``).  At a fixed throttle that torque falls as
    the speed rises (the throttled air is shared by more cycles), so the band is one interval:
    its low end is where a wide throttle's torque comes down to what the dyno can absorb,
    its high end where the torque falls below the least it absorbs (its back-emf brakes
    above 3836 rpm).  Ends are rounded inwards to 1 rpm; a band that reaches down to
    :data:`MODEL_MIN_SPEED_RPM` starts at 0.  ``(max_rpm, max_rpm)`` when no speed fits (from
    about 22 deg on: wide enough that the dyno absorbs it only above 4135 rpm, where it can
    hold nothing steady).
    """
    rounded = DynoBound(round(float(bound.current_a), 1), round(float(bound.voltage_v), 2))
    return _band(params, round(float(throttle_deg), 2), rounded, round(float(max_rpm)))


@functools.lru_cache(maxsize=1024)
def _band(params: BenchParams, throttle_deg: float, bound: DynoBound, max_rpm: int) -> tuple[float, float]:
    tables = _tables(params)

    def over_nm(speed_rpm: float) -> float:  # > 0: more than the dyno absorbs
        return _held_torque_nm(params, tables, throttle_deg, speed_rpm) - dyno_torque_range_nm(params.dyno, speed_rpm, bound)[1]

    def under_nm(speed_rpm: float) -> float:  # < 0: less than the dyno must absorb (or more drag than it supplies)
        return _held_torque_nm(params, tables, throttle_deg, speed_rpm) - dyno_torque_range_nm(params.dyno, speed_rpm, bound)[0]

    lo_rpm, hi_rpm = MODEL_MIN_SPEED_RPM, float(max_rpm)
    if over_nm(hi_rpm) > 0.0 or under_nm(lo_rpm) < 0.0:
        return float(max_rpm), float(max_rpm)
    lo = 0.0 if over_nm(lo_rpm) <= 0.0 else math.ceil(float(scipy.optimize.brentq(over_nm, lo_rpm, hi_rpm, xtol=0.1)))
    hi = hi_rpm if under_nm(hi_rpm) >= 0.0 else math.floor(float(scipy.optimize.brentq(under_nm, lo_rpm, hi_rpm, xtol=0.1)))
    if hi < lo:  # too wide to absorb below the speed where it is already too little to hold
        return float(max_rpm), float(max_rpm)
    return float(lo), float(hi)


@functools.lru_cache(maxsize=8)
def _tables(params: BenchParams) -> KernelTables:
    return build_tables(params, LimitParams(), SensorParams())
