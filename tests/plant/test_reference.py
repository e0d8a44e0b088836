"""The fast kernel against a slow solve_ivp reference on the same equations, and compiled vs uncompiled."""

from __future__ import annotations

import numpy as np

from engine_core.plant import layout as L
from engine_core.plant.bench import Bench, armature_shaft_zoh
from engine_core.plant.engine import psi_exact, psi_table
from engine_core.plant.kernel import run_kernel
from engine_core.plant.params import BenchParams, EngineParams
from engine_core.plant.reference import reference_speed_mode


def test_fast_kernel_matches_reference_integration_on_a_throttle_step() -> None:
    n = 600  # 0.6 s: 5 -> 10 deg at 0.1 s, covering ETC, manifold, delay and the dyno PI transient
    cmd = np.where(np.arange(n) < 100, 5.0, 10.0)
    bench = Bench(throttle_deg=5.0)
    ref = reference_speed_mode(bench, cmd, 2000.0)
    block, code = bench.advance(cmd, np.ones(n, dtype=np.int64), np.full(n, 2000.0), np.zeros(n))
    assert code == L.CODE_OK
    # Tolerances (measured 0.22 rpm, 0.0045 kPa, 0.0084 Nm, 1.4 A): the kernel holds T_e over
    # each 1 ms and samples the fuel history at 1 kHz; the reference integrates both continuously.
    assert np.max(np.abs(block[L.O_SPEED] - ref["speed_rpm"])) < 0.5
    assert np.max(np.abs(block[L.O_P_IM] - ref["manifold_pressure_kpa"])) < 0.05
    assert np.max(np.abs(block[L.O_TORQUE] - ref["engine_torque_nm"])) < 0.05
    assert np.max(np.abs(block[L.O_CURRENT] - ref["dyno_current_a"])) < 3.0


def test_compiled_and_uncompiled_kernel_are_bit_identical() -> None:
    n = 200
    cmd = np.where(np.arange(n) < 50, 5.0, 9.0)
    outs = []
    for fn in (run_kernel, run_kernel.py_func):
        b = Bench(throttle_deg=5.0)
        out = np.empty((L.N_CHANNELS, n))
        t = b.tables
        fn(
            b.state,
            b.buffer,
            t.constants,
            t.psi,
            t.c_ev,
            t.boost_pa,
            t.friction_base_pa,
            t.area_m2,
            t.turbo_decay,
            cmd,
            np.ones(n, dtype=np.int64),
            np.full(n, 2000.0),
            np.zeros(n),
            np.zeros(n),
            np.zeros(n),
            out,
            0,
        )
        outs.append(out)
    assert np.array_equal(outs[0], outs[1])


def test_psi_table_accuracy() -> None:
    e = EngineParams()
    tab = psi_table(e)
    grid = np.linspace(0.0, 1.0, 20_011)
    exact = np.array([psi_exact(float(p), e.gamma, e.pressure_ratio_linear) for p in grid])
    approx = np.interp(grid, np.linspace(0.0, 1.0, len(tab)), tab)
    assert np.max(np.abs(approx - exact)) < 2e-6  # measured 9.9e-7  # Psi is about 0.68 when choked


def test_armature_shaft_zoh_matches_scipy_cont2discrete() -> None:
    from scipy.signal import cont2discrete

    p = BenchParams()
    d, s = p.dyno, p.shaft
    a = np.array(
        [
            [-d.armature_resistance_ohm / d.armature_inductance_h, -d.back_emf_constant_v_per_rad_s / d.armature_inductance_h],
            [d.torque_constant_nm_per_a / s.inertia_kgm2, -s.friction_nms_per_rad / s.inertia_kgm2],
        ]
    )
    b = np.diag([1.0 / d.armature_inductance_h, 1.0 / s.inertia_kgm2])
    ad, bd, *_ = cont2discrete((a, b, np.eye(2), np.zeros((2, 2))), 1e-3, method="zoh")
    phi, gam = armature_shaft_zoh(p, 1e-3)
    np.testing.assert_allclose(phi, ad, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(gam, bd, rtol=1e-10, atol=1e-12)
    assert abs(phi[0, 0] - np.exp(-1e-3 / (d.armature_inductance_h / d.armature_resistance_ohm))) < 0.01  # plant.md: 0.347


def test_kernel_tables_match_the_exact_functions() -> None:
    """Throttle area and turbo-lag decay tables against the exact expressions."""
    from engine_core.plant.bench import build_tables
    from engine_core.plant.engine import throttle_area_m2 as exact_area
    from engine_core.plant.kernel import TURBO_TABLE_STEP_KG_S
    from engine_core.plant.params import LimitParams, SensorParams

    p = BenchParams()
    e = p.engine
    t = build_tables(p, LimitParams(), SensorParams())
    angles = np.linspace(0.0, 74.0, 7919)
    approx = np.interp(angles, np.linspace(0.0, 74.0, len(t.area_m2)), t.area_m2)
    exact = np.array(
        [
            exact_area(
                float(a),
                e.throttle_diameter_m,
                e.throttle_closed_angle_deg,
                e.throttle_discharge_coefficient,
                e.throttle_leak_area_m2,
            )
            for a in angles
        ]
    )
    assert np.max(np.abs(approx - exact)) < 1e-11  # m²; the smallest area is the 7 mm² leak
    flows = np.linspace(0.0, 0.39, 5003)
    tau = np.clip(0.6 * (0.05 / np.maximum(flows, 1e-6)) ** 0.7, 0.15, 2.5)
    decay = np.interp(flows, TURBO_TABLE_STEP_KG_S * np.arange(len(t.turbo_decay)), t.turbo_decay)
    # 2.1e-7 measured, at the clip kinks between nodes: < 0.1 % of the per-period change 1 - decay >= 4e-4.
    assert np.max(np.abs(decay - np.exp(-1e-3 / tau))) < 5e-7
