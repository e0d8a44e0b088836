"""Steady-state physics of the bench against plant.md §4a and the torque balance."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from engine_core.config import parse_run_config
from engine_core.plant import Bench, BenchParams, engine_steady_state
from engine_core.plant.bench import build_tables
from engine_core.plant.params import LimitParams, SensorParams
from engine_core.simulation import simulate_bench

# plant.md §4a (prototype MVEM, 2000 rpm held by the dyno): brake torque at 3/5/10 deg.
PLANT_MD_TORQUE_NM = {3.0: 23.1, 5.0: 49.6, 10.0: 95.0}


def _held_run(throttle_deg: float, duration_s: float = 3.0):
    cfg = parse_run_config(
        {
            "kind": "bench",
            "duration_s": duration_s,
            "initial": {"throttle_deg": throttle_deg},
            "throttle": {"type": "constant", "value_deg": throttle_deg},
        }
    )
    return simulate_bench(cfg)


@pytest.mark.parametrize("throttle_deg", [3.0, 5.0, 10.0])
def test_brake_torque_matches_plant_md(throttle_deg: float) -> None:
    res = _held_run(throttle_deg)
    torque = res.channels["engine_torque_nm"][-500:].mean()
    # Issue floor: within ±15 %; we hold the calibration to ±2 % of the plant.md table.
    assert torque == pytest.approx(PLANT_MD_TORQUE_NM[throttle_deg], rel=0.02)


def test_torque_monotonic_in_throttle_0_to_12_deg() -> None:
    params = BenchParams()
    tables = build_tables(params, LimitParams(), SensorParams())
    torques = [engine_steady_state(params, tables, a, 2000.0).engine_torque_nm for a in np.arange(0.0, 12.01, 0.25)]
    assert np.all(np.diff(torques) > 0.0)


@pytest.mark.parametrize("throttle_deg", [3.0, 5.0, 10.0])
def test_torque_balance_at_steady_state(throttle_deg: float) -> None:
    res = _held_run(throttle_deg)
    ch = res.channels
    omega = ch["speed_rpm"][-200:] * np.pi / 30.0
    residual = ch["engine_torque_nm"][-200:] - (ch["dyno_torque_nm"][-200:] + 0.089 * omega)
    assert np.max(np.abs(residual)) < 0.5  # issue tolerance 0.5 Nm (it is ~1e-9 here)


@settings(max_examples=25, deadline=None)
@given(throttle_deg=st.floats(0.0, 40.0), speed_rpm=st.floats(1000.0, 4500.0))
def test_kernel_stays_at_the_solved_equilibrium(throttle_deg: float, speed_rpm: float) -> None:
    """The steady-state solver and the kernel agree: starting there, nothing drifts.

    Only inside the dyno's envelope: current below its 450 A limit and the drive voltage
    ``Ke w + R i`` below the 96 V bus (authority ends near 3800 rpm).
    """
    bench = Bench(throttle_deg=throttle_deg, speed_rpm=speed_rpm)
    current_a = bench.state[3]
    assume(abs(current_a) < 440.0)
    assume(0.239 * speed_rpm * np.pi / 30.0 + 16.95e-3 * current_a < 95.0)
    n = 300
    block, code = bench.advance(np.full(n, throttle_deg), np.ones(n, dtype=np.int64), np.full(n, speed_rpm), np.zeros(n))
    assert code == 0
    assert np.ptp(block[1]) < 0.05  # rpm
    assert np.ptp(block[15]) < 0.05  # kPa; boost lag may settle by a few Pa
    assert np.ptp(block[7]) < 0.05  # Nm
