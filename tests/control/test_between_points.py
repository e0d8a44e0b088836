"""GS + DOB between scheduling points on the plant that is really there (the 7.5 / 8.75 deg finding).

The design's grid check flags GS + DOB as unstable at 7.5 and 8.75 deg: it runs the controller
interpolated at those throttles (gains and observers blended 0.5 / 0.5 and 0.25 / 0.75 of the 5
and 10 deg designs) on the *5 deg model*, a frozen-plant worst case.  At 7.5 deg the plant is
the 7.5 deg plant.  Oracles here: models identified at 7.5 and 8.75 deg by the same experiment,
the closed-loop poles of the sampled loop against python-control's own interconnection
(the dominant pole to 1e-9), and the nonlinear bench settling after a load step at that operating point.
"""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from engine_core._blas import single_blas_thread
from engine_core.config import CruiseDesignConfig, StepsLoad
from engine_core.control.combined_loop import _pid_polys, _plant_ss, check_point, closed_loop_matrix
from engine_core.control.cruise import CruiseDesign, _identify_point, design_cruise, simulate_cruise
from engine_core.control.disturbance_observer import ObserverDesign
from engine_core.control.loop import SpeedLoopPlant
from engine_core.plant.bench import build_tables, engine_steady_state
from engine_core.plant.params import LimitParams, SensorParams

BETWEEN_DEG = (7.5, 8.75)


@pytest.fixture(scope="module")
def design() -> CruiseDesign:
    return single_blas_thread(design_cruise)(CruiseDesignConfig())


def _blended(design: CruiseDesign, throttle_deg: float) -> list[tuple[ObserverDesign, float]]:
    obs = design.observers[design.config.dob.model]
    return [(o, w) for o, w in zip(obs, design.schedule.weights(throttle_deg), strict=True) if w > 0.0]


def _python_control_poles(plant: SpeedLoopPlant, design: CruiseDesign, throttle_deg: float) -> np.ndarray:
    """``u = H e + G u``, ``e = -y`` built from python-control blocks (an interconnection of its own)."""
    dt = float(plant.engine.dt)
    h = ct.ss(ct.sample_system(ct.tf(*_pid_polys(design.schedule.gains_at(throttle_deg))), dt, method="tustin"))
    g = ct.ss([], [], [], [[0.0]], dt)
    for o, w in _blended(design, throttle_deg):
        h = ct.parallel(h, w * np.pi / 30.0 * ct.ss(ct.sample_system(ct.tf(*o.measurement_filter), dt, method="tustin")))
        delay = ct.tf([1.0], [1.0] + [0.0] * round(o.delay_s / dt), dt)
        g = ct.parallel(g, w * ct.ss(ct.sample_system(ct.tf(*o.throttle_filter), dt, method="tustin") * delay))
    c_eq = ct.series(ct.feedback(ct.ss([], [], [], [[1.0]], dt), g, sign=1), h)
    return np.asarray(ct.poles(ct.feedback(ct.series(c_eq, plant.system()), 1)))


@pytest.mark.parametrize("throttle_deg", BETWEEN_DEG)
def test_interpolated_dob_is_stable_on_the_model_identified_there(design: CruiseDesign, throttle_deg: float) -> None:
    cfg = design.config
    ss_model, _, _ = single_blas_thread(_identify_point)(cfg, throttle_deg, 0)
    plant = SpeedLoopPlant.from_model(ss_model, cfg.plant.to_params().shaft, cfg.speed_filter_hz)
    gains, observers = design.schedule.gains_at(throttle_deg), _blended(design, throttle_deg)
    check = check_point(
        plant, gains, observers, throttle_deg=throttle_deg, model_throttle_deg=throttle_deg, ms_bound=4.0, on_grid=False
    )
    mine = np.abs(np.linalg.eigvals(closed_loop_matrix(_plant_ss(plant), gains, observers, float(plant.engine.dt))))
    ref = np.abs(_python_control_poles(plant, design, throttle_deg))
    # Repeated poles (the delay lines' at z = 0, the Q filters' n-fold pole near 0.73) split
    # numerically by about eps^(1/n): the dominant pole to 1e-9, the cluster to 1e-4.
    assert mine.shape == ref.shape
    assert mine.max() == pytest.approx(ref.max(), abs=1e-9)
    np.testing.assert_allclose(np.sort(mine[mine > 0.05]), np.sort(ref[ref > 0.05]), atol=1e-4)
    assert check.stable and check.largest_pole_abs < 1.0  # measured 0.9768 (7.5 deg), 0.9749 (8.75 deg)
    assert check.ms < 4.0  # measured 3.03, 2.72: above the 2.5 bound (a robustness flag), not unstable


@pytest.mark.parametrize("throttle_deg", BETWEEN_DEG)
def test_bench_settles_after_a_load_step_at_that_operating_point(design: CruiseDesign, throttle_deg: float) -> None:
    cfg = design.config
    params = cfg.plant.to_params()
    tables = build_tables(params, LimitParams(), SensorParams())
    friction_nm = params.shaft.friction_nms_per_rad * cfg.speed_rpm * np.pi / 30.0
    load_nm = engine_steady_state(params, tables, throttle_deg, cfg.speed_rpm).engine_torque_nm - friction_nm
    res, _ = simulate_cruise(
        design, "gain_scheduled_dob", StepsLoad(type="steps", initial_nm=load_nm, steps=[(1.0, load_nm + 2.0)]), duration_s=8.0
    )
    dev = np.abs(res.channels["speed_rpm"] - cfg.speed_rpm)
    t = res.channels["time_s"]
    assert res.status == "succeeded"
    assert dev[(t > 1.0) & (t < 3.0)].max() > 1.0  # the step moves the speed (measured about 9 rpm)
    assert dev[t > 6.0].max() < 0.05  # and the loop settles: an unstable loop would grow instead
