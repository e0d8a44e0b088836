"""The compiled cruise loop against the Python controller it compiles (cross-implementation oracle).

:func:`engine_core.control.cruise_loop.simulate_cruise_loop` does the controller's arithmetic
in the same order as :class:`~engine_core.control.cruise_controller.CruiseController` stepped
by :func:`~engine_core.simulation.simulate_bench`; both are IEEE double without fast-math,
so the runs agree to rounding (tolerance 1e-9 rpm / deg; measured: bit-identical).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from engine_core.config import (
    PAPER_RAMP_UP,
    BenchConfig,
    ConstantThrottle,
    CruiseDesignConfig,
    DynoConfig,
    InitialConfig,
    LoadProfile,
    NoiseConfig,
    StepsLoad,
)
from engine_core.control.cruise import CruiseDesign, balance_throttle_deg, design_cruise, load_to_throttle_table
from engine_core.control.cruise_controller import CruiseController
from engine_core.control.cruise_loop import simulate_cruise_loop
from engine_core.control.gain_schedule import GainSchedule
from engine_core.simulation import load_signal, simulate_bench

KINDS = ("fixed_pid", "gain_scheduled", "gain_scheduled_matched_ms", "gain_scheduled_dob", "gain_scheduled_dob_measured")
#: A load step the 200 deg/s rate limit and 2 rpm of noise act on (saturation and anti-windup paths).
STEP = StepsLoad(type="steps", initial_nm=20.0, steps=[(1.0, 60.0)])


@pytest.fixture(scope="module")
def design() -> CruiseDesign:
    return design_cruise(CruiseDesignConfig())


def _both(design: CruiseDesign, kind: str, load: LoadProfile, noise_rpm: float) -> tuple:
    cfg = design.config
    params = cfg.plant.to_params()
    load0 = float(load_signal(load, np.zeros(1))[0])
    thr0 = balance_throttle_deg(params, cfg.speed_rpm, load0)
    bench = BenchConfig(
        kind="bench",
        duration_s=6.0,
        seed=7,
        plant=cfg.plant,
        initial=InitialConfig(throttle_deg=thr0, speed_rpm=cfg.speed_rpm),
        dyno=DynoConfig(mode="torque", setpoint_rpm=cfg.speed_rpm, load=load),
        throttle=ConstantThrottle(value_deg=thr0),
        noise=NoiseConfig(speed_noise_rpm=noise_rpm),
    )
    table = load_to_throttle_table(params, cfg.speed_rpm, cfg.max_throttle_deg) if kind.endswith("measured") else None

    def controller() -> CruiseController:
        return CruiseController(design, kind, cfg.speed_rpm, thr0, load0, 1e-3, table)

    return simulate_bench(bench, controller=controller()), simulate_cruise_loop(bench, controller())


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize(("load", "noise_rpm"), [(PAPER_RAMP_UP, 0.5), (STEP, 2.0)], ids=["ramp", "step"])
def test_compiled_loop_equals_the_python_controller(design: CruiseDesign, kind: str, load: LoadProfile, noise_rpm: float) -> None:
    ref, fast = _both(design, kind, load, noise_rpm)
    assert (fast.status, fast.reason) == (ref.status, ref.reason)
    assert set(fast.channels) == set(ref.channels)
    for name in ("speed_rpm", "speed_measured_rpm", "throttle_command_deg", "throttle_deg", "load_torque_nm"):
        np.testing.assert_allclose(fast.channels[name], ref.channels[name], rtol=0.0, atol=1e-9, err_msg=name)
    # The run moves: the comparison is not between two constant signals.
    assert np.ptp(ref.channels["throttle_command_deg"]) > 1.0


def test_extrapolated_schedule_and_a_single_point(design: CruiseDesign) -> None:
    """The off-grid rule ``extrapolate`` and a one-point schedule take other branches of the segment search."""
    for schedule in (
        dataclasses.replace(design.schedule, rule="extrapolate"),
        GainSchedule(design.schedule.throttle_deg[1:2], design.schedule.gains[1:2]),
    ):
        ref, fast = _both(dataclasses.replace(design, schedule=schedule), "gain_scheduled", STEP, 0.5)
        np.testing.assert_allclose(
            fast.channels["throttle_command_deg"], ref.channels["throttle_command_deg"], rtol=0.0, atol=1e-9
        )
