"""Cruise control on the bench: the issue's floors, with the prototype's figures as context.

All floors are for both paper ramps at the default Ms <= 1.5 (issue 4); the measured
figures of this implementation are printed by ``bench/bench_paper.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from engine_core.config import PAPER_RAMP_DOWN, PAPER_RAMP_UP, CruiseDesignConfig, NoiseConfig, StepsLoad
from engine_core.control.cruise import CruiseDesign, design_cruise, simulate_cruise

RAMPS = {"ramp_up": PAPER_RAMP_UP, "ramp_down": PAPER_RAMP_DOWN}


@pytest.fixture(scope="module")
def design() -> CruiseDesign:
    return design_cruise(CruiseDesignConfig())


@pytest.fixture(scope="module")
def metrics(design: CruiseDesign) -> dict:
    out: dict = {}
    for name, load in RAMPS.items():
        out[name] = {k: simulate_cruise(design, k, load)[1] for k in ("fixed_pid", "gain_scheduled", "gain_scheduled_dob", "gain_scheduled_dob_measured")}
    return out


def test_every_scheduling_point_is_stable_and_meets_the_bound(design: CruiseDesign) -> None:
    for p in design.points:
        assert p.report.stable
        assert p.report.ms <= 1.5 * 1.001
        assert all(abs(z) < 1.0 for z in p.report.closed_loop_poles)
    assert design.fixed_report.stable and design.fixed_report.ms <= 1.5 * 1.001
    # The same bound for the fixed PID: tuned at 5 deg, it equals the 5 deg scheduled gains.
    assert design.fixed_gains == design.points[1].gains


@pytest.mark.parametrize("ramp", list(RAMPS))
def test_gain_scheduling_beats_the_fixed_pid(metrics: dict, ramp: str) -> None:
    m = metrics[ramp]
    assert m["gain_scheduled"]["max_deviation_rpm"] <= 25.0  # floor; prototype 14.6 / 14.2
    assert m["gain_scheduled"]["max_deviation_rpm"] < m["fixed_pid"]["max_deviation_rpm"]


@pytest.mark.parametrize("ramp", list(RAMPS))
def test_disturbance_observer_floors(metrics: dict, ramp: str) -> None:
    gs, dob = metrics[ramp]["gain_scheduled"], metrics[ramp]["gain_scheduled_dob"]
    assert dob["max_deviation_rpm"] <= 10.0  # floor; prototype 4.8
    assert dob["rmse_rpm"] <= 2.0  # floor; prototype 0.66
    assert dob["max_deviation_rpm"] <= 0.6 * gs["max_deviation_rpm"]  # >= 40 % reduction
    assert dob["rmse_rpm"] <= 0.5 * gs["rmse_rpm"]  # >= 50 % reduction
    assert metrics[ramp]["gain_scheduled_dob_measured"]["max_deviation_rpm"] < gs["max_deviation_rpm"]


def test_dob_with_encoder_noise_keeps_max_deviation_within_10_rpm() -> None:
    noisy = design_cruise(CruiseDesignConfig(noise=NoiseConfig(speed_noise_rpm=0.5)))
    for load in RAMPS.values():
        _, m = simulate_cruise(noisy, "gain_scheduled_dob", load, seed=1)
        assert m["max_deviation_rpm"] <= 10.0


def test_load_steps_are_rejected_and_reported(design: CruiseDesign) -> None:
    steps = StepsLoad(type="steps", initial_nm=20.0, steps=[(2.0, 50.0), (12.0, 30.0)])
    res, m = simulate_cruise(design, "gain_scheduled_dob", steps, duration_s=20.0)
    assert res.status == "ok" and m["recovered"]
    assert abs(res.channels["speed_rpm"][-1] - 2000.0) < 2.0  # integral action removes the steady error


def test_observer_costs_robustness(design: CruiseDesign) -> None:
    """The DOB trades robustness for rejection: the combined loop's Ms exceeds the PID's."""
    for j, p in enumerate(design.points):
        assert design.observer_ms["single"][j] > p.report.ms
    assert np.isfinite(design.observer_ms["scheduled"]).all()
