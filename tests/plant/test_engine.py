"""The mean-value engine relations (plant/engine.py) against their closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine_core.plant import layout as L
from engine_core.plant.bench import build_tables
from engine_core.plant.engine import (
    boost_target_pa,
    critical_pressure_ratio,
    cylinder_flow_gain,
    exhaust_pressure_pa,
    fuel_per_rad_kg,
    induction_delay_s,
    psi_exact,
    throttle_area_m2,
    turbo_time_constant_s,
)
from engine_core.plant.params import BenchParams, LimitParams, SensorParams

C = build_tables(BenchParams(), LimitParams(), SensorParams()).constants


def test_exhaust_pressure_is_affine_in_flow_and_boost() -> None:
    p0 = exhaust_pressure_pa(0.0, C[L.C_P_AMB], C)
    assert p0 == pytest.approx(C[L.C_P_AMB] + C[L.C_PEM_OFFSET])
    assert exhaust_pressure_pa(0.02, C[L.C_P_AMB], C) - p0 == pytest.approx(0.02 * C[L.C_PEM_PER_FLOW])
    assert exhaust_pressure_pa(0.0, C[L.C_P_AMB] + 50e3, C) - p0 == pytest.approx(50e3 * C[L.C_PEM_BOOST])
    assert exhaust_pressure_pa(0.0, C[L.C_P_AMB] - 20e3, C) == pytest.approx(p0)  # vacuum gives no coupling


def test_boost_target_from_no_demand_to_full_demand() -> None:
    assert boost_target_pa(C[L.C_BOOST_A0] - 1.0, 200e3, 0.0, C) == pytest.approx(C[L.C_P_AMB])
    assert boost_target_pa(C[L.C_BOOST_A1] + 1.0, 200e3, 0.0, C) == pytest.approx(200e3)
    mid = 0.5 * (C[L.C_BOOST_A0] + C[L.C_BOOST_A1])  # smoothstep(1/2) = 1/2
    assert boost_target_pa(mid, 200e3, 0.0, C) == pytest.approx(0.5 * (C[L.C_P_AMB] + 200e3))
    assert boost_target_pa(mid, 200e3, 0.01, C) == pytest.approx(0.5 * (C[L.C_P_AMB] + 200e3) - C[L.C_K_LOSS] * 1e-4)


def test_turbo_lag_power_law_and_clamps() -> None:
    w0 = C[L.C_W_TC0]
    assert turbo_time_constant_s(w0, C) == pytest.approx(min(max(C[L.C_TAU_TC0], C[L.C_TAU_TC_MIN]), C[L.C_TAU_TC_MAX]))
    assert turbo_time_constant_s(1e-9, C) == C[L.C_TAU_TC_MAX] and turbo_time_constant_s(10.0, C) == C[L.C_TAU_TC_MIN]


def test_induction_delay_is_theta_over_6n_and_capped() -> None:
    assert induction_delay_s(2000.0, C) == pytest.approx(C[L.C_IND_DEG] / 12_000.0)
    assert induction_delay_s(0.0, C) == pytest.approx(min(C[L.C_IND_DEG] / 6.0, C[L.C_MAX_DELAY_S]))


def test_cylinder_gain_and_fuel_at_standstill() -> None:
    w = 2000 * math.pi / 30
    assert cylinder_flow_gain(0.9, w, C) == pytest.approx(0.9 * C[L.C_VD_M3] * w / (4 * math.pi * C[L.C_RT_IM] * (C[L.C_RC] - 1)))
    assert cylinder_flow_gain(0.9, -5.0, C) == 0.0
    assert fuel_per_rad_kg(0.02, 0.5, C) == 0.0  # no fuel below 1 rad/s
    assert fuel_per_rad_kg(0.02, w, C) * w * C[L.C_AFS_LAMBDA] == pytest.approx(0.02)  # air / AFR = fuel


def test_throttle_area_and_choked_flow_function() -> None:
    p = BenchParams().engine
    closed = throttle_area_m2(
        0.0, p.throttle_diameter_m, p.throttle_closed_angle_deg, p.throttle_discharge_coefficient, p.throttle_leak_area_m2
    )
    assert closed == pytest.approx(p.throttle_leak_area_m2)
    g = p.gamma
    pcr = critical_pressure_ratio(g)
    assert pcr == pytest.approx((2 / (g + 1)) ** (g / (g - 1)))
    choked = psi_exact(0.2, g, p.pressure_ratio_linear)
    assert (
        choked == pytest.approx(psi_exact(pcr, g, p.pressure_ratio_linear)) and psi_exact(1.0, g, p.pressure_ratio_linear) == 0.0
    )
    assert np.isfinite(choked) and choked > 0
