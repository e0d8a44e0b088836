"""Dynamic behaviour: dyno PI recovery, runaway and trip, bumpless mode changes, clamps."""

from __future__ import annotations

import numpy as np
import pytest

from engine_core.config import parse_run_config
from engine_core.plant import layout as L
from engine_core.simulation import simulate_bench


def _run(doc: dict):
    return simulate_bench(parse_run_config({"kind": "bench", **doc}))


def test_dyno_pi_recovers_after_throttle_steps() -> None:
    res = _run({"duration_s": 12.0, "throttle": {"type": "steps", "initial_deg": 5.0, "steps": [[1.0, 10.0], [6.0, 3.0]]}})
    t, err = res.channels["time_s"], res.channels["speed_rpm"] - 2000.0
    up = err[(t >= 1.0) & (t < 6.0)]
    down = err[t >= 6.0]
    peak_up, peak_down = up.max(), down.min()
    print(f"peak deviation after 5->10 deg: {peak_up:+.1f} rpm, after 10->3 deg: {peak_down:+.1f} rpm")
    # plant.md §4c prototype: +30 rpm and -39 rpm; the loop must brake (positive error on more throttle).
    assert 20.0 < peak_up < 40.0
    assert -50.0 < peak_down < -25.0
    # Integral action: back within 2 rpm of the setpoint 5 s after each step (tau about 1.1 s).
    assert abs(err[(t > 5.8) & (t < 6.0)]).max() < 2.0
    assert abs(err[t > 11.5]).max() < 2.0


def test_dyno_off_runaway_trips_before_6500_rpm() -> None:
    res = _run({"duration_s": 10.0, "dyno": {"mode": "off"}, "throttle": {"type": "constant", "value_deg": 20.0}})
    assert res.status == "tripped"
    assert res.trip_time_s is not None and res.trip_time_s < 10.0
    speed = res.channels["speed_measured_rpm"]
    assert speed.max() < 6500.0
    assert speed[-1] > 6000.0 and np.all(speed[:-1] <= 6000.0)  # the trip sample is the last one
    assert res.channels["time_s"][-1] == pytest.approx(res.trip_time_s)
    assert int(res.channels["flags"][-1]) & L.FLAG_TRIP
    kinds = [e["kind"] for e in res.events]
    assert kinds.index("overspeed_warning") < kinds.index("trip")


def test_configurable_trip_threshold() -> None:
    res = _run(
        {
            "duration_s": 10.0,
            "dyno": {"mode": "off"},
            "throttle": {"type": "constant", "value_deg": 20.0},
            "limits": {"overspeed_warning_rpm": 3000.0, "overspeed_trip_rpm": 3500.0},
        }
    )
    assert res.status == "tripped"
    assert 3500.0 < res.channels["speed_measured_rpm"][-1] < 3600.0


def test_mode_changes_are_bumpless() -> None:
    """Speed -> torque mode at the held load, then back: no speed jump, no current spike."""
    base = _run({"duration_s": 2.0, "initial": {"throttle_deg": 5.0}})
    held_load = float(base.channels["dyno_torque_nm"][-1])
    res = _run(
        {
            "duration_s": 4.0,
            "dyno": {
                "mode": "speed",
                "load": {"type": "constant", "torque_nm": held_load},
                "events": [{"time_s": 1.0, "mode": "torque"}, {"time_s": 2.5, "mode": "speed"}],
            },
        }
    )
    speed, cur = res.channels["speed_rpm"], res.channels["dyno_current_a"]
    assert np.ptp(speed) < 1.0  # rpm, over both switches
    assert np.max(np.abs(np.diff(cur))) < 5.0  # A per ms; the held current is about -22 A


def test_setpoint_ramp_rate_is_respected() -> None:
    res = _run(
        {
            "duration_s": 3.0,
            "initial": {"throttle_deg": 5.0},
            "dyno": {"ramp_rate_rpm_per_s": 500.0, "events": [{"time_s": 0.5, "setpoint_rpm": 2500.0}]},
        }
    )
    sp = res.channels["speed_setpoint_rpm"]
    assert np.max(np.diff(sp)) <= 500.0 * 1e-3 + 1e-9
    assert sp[-1] == pytest.approx(2500.0)
    assert res.channels["speed_rpm"][-1] == pytest.approx(2500.0, abs=15.0)


def test_current_clamp_limits_dyno_torque() -> None:
    res = _run(
        {
            "duration_s": 2.0,
            "initial": {"throttle_deg": 10.0},
            "throttle": {"type": "constant", "value_deg": 10.0},
            "dyno": {"mode": "torque", "load": {"type": "constant", "torque_nm": 200.0}},
        }
    )
    assert np.max(np.abs(res.channels["dyno_current_a"])) <= 450.0 + 1e-6
    assert "current_clamp" in [e["kind"] for e in res.events]


def test_torque_mode_steady_speed_balances_load() -> None:
    """Torque mode: the engine settles where T_e = load + B w (plant.md: 10 Nm load -> 3.44 deg at 2000 rpm)."""
    res = _run(
        {
            "duration_s": 20.0,
            "initial": {"throttle_deg": 3.44},
            "throttle": {"type": "constant", "value_deg": 3.44},
            "dyno": {"mode": "torque", "load": {"type": "constant", "torque_nm": 10.0}},
        }
    )
    ch = res.channels
    omega = ch["speed_rpm"][-1] * np.pi / 30.0
    assert ch["engine_torque_nm"][-1] == pytest.approx(ch["dyno_torque_nm"][-1] + 0.089 * omega, abs=0.1)
    assert ch["speed_rpm"][-1] == pytest.approx(2000.0, abs=60.0)


def test_external_throttle_controller_hook() -> None:
    """A controller returning a constant reproduces the constant-throttle run exactly, and
    a P controller on speed sees the previous sample (one-period computation delay)."""
    cfg = {"duration_s": 1.0, "throttle": {"type": "constant", "value_deg": 7.0}}
    plain = _run(cfg)
    seen: list[float] = []

    def constant(time_s: float, previous: np.ndarray) -> float:
        seen.append(float(previous[L.O_TIME]))
        return 7.0

    hooked = simulate_bench(parse_run_config({"kind": "bench", **cfg}), controller=constant)
    assert np.array_equal(plain.channels["speed_rpm"], hooked.channels["speed_rpm"])
    assert np.isnan(seen[0]) and seen[1] == 0.0 and seen[-1] == pytest.approx(0.998)
