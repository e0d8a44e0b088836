"""The continuous-time python-control form of the loop against the fast kernel."""

from __future__ import annotations

import control as ct
import numpy as np

from engine_core.plant import layout as L
from engine_core.plant.bench import Bench
from engine_core.plant.continuous import STATES, speed_mode_system


def test_steady_state_of_the_kernel_is_an_equilibrium_of_the_continuous_loop() -> None:
    bench = Bench(throttle_deg=5.0)
    loop, x0 = speed_mode_system(bench)
    rate = loop.updfcn(0.0, x0, np.array([5.0, 2000.0]), {})
    # Both solve the same relations for the equilibrium: measured 0 except 5e-14 rad/s^2.
    assert np.max(np.abs(rate)) < 1e-6, dict(zip(STATES, rate, strict=True))
    a = ct.linearize(loop, x0, np.array([5.0, 2000.0])).A
    assert np.all(np.linalg.eigvals(a).real < 0.0)  # the dyno-held loop is stable


def test_continuous_loop_tracks_the_kernel_through_throttle_steps() -> None:
    n = 1500  # 5 -> 8 deg at 0.1 s, 8 -> 4 deg at 0.8 s
    k = np.arange(n)
    cmd = np.where(k < 100, 5.0, np.where(k < 800, 8.0, 4.0))
    bench = Bench(throttle_deg=5.0)
    loop, x0 = speed_mode_system(bench)
    block, code = bench.advance(cmd, np.ones(n, dtype=np.int64), np.full(n, 2000.0), np.zeros(n))
    assert code == L.CODE_OK
    r = ct.input_output_response(loop, k * 1e-3, np.vstack((cmd, np.full(n, 2000.0))), x0, solve_ivp_method="Radau")
    # Tolerances (measured 0.64 rpm of a 38 rpm swing, 0.87 Nm of a 45 Nm swing): the continuous
    # PI, the Padé delay and python-control's linear input interpolation against the kernel's
    # digital PI, exact delay line and held inputs.
    assert np.max(np.abs(r.outputs[0] - block[L.O_SPEED])) < 1.5
    assert np.max(np.abs(r.outputs[1] - block[L.O_TORQUE])) < 2.0
