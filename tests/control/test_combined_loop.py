"""Combined-loop checks (defect 5): the sampled loop's poles against python-control's own
interconnection, and a known-truth plant whose loop becomes unstable as its gain rises."""

from __future__ import annotations

import control as ct
import numpy as np

from engine_core.control.combined_loop import _plant_ss, check_point, check_schedule, closed_loop_matrix
from engine_core.control.disturbance_observer import design_observer
from engine_core.control.gain_schedule import GainSchedule
from engine_core.control.loop import SpeedLoopPlant, frequency_response, pid_system
from engine_core.control.pid import PIDGains

DT = 0.01


def _plant(gain_nm_per_deg: float) -> SpeedLoopPlant:
    """First-order engine (50 ms) with 30 ms of delay at 100 Hz, the shaft of Table 3, a 40 Hz speed filter."""
    g = ct.sample_system(ct.tf([gain_nm_per_deg], [0.05, 1.0]), DT) * ct.tf([1.0], [1.0, 0.0, 0.0, 0.0], DT)
    return SpeedLoopPlant(ct.ss(g), speed_filter_hz=40.0)


GAINS = PIDGains(0.005, 0.025, 0.0006, 0.01)
OBS = design_observer(np.array([13.0 * 20.0]), np.array([1.0, 20.0]), kind="unmeasured", q_cutoff_hz=5.0, delay_s=0.03)


def test_closed_loop_poles_equal_python_controls_interconnection() -> None:
    pl = _plant(13.0)
    mine = np.sort_complex(np.linalg.eigvals(closed_loop_matrix(_plant_ss(pl), GAINS, [(OBS, 1.0)], DT)))
    c = ct.sample_system(pid_system(GAINS), DT, method="tustin")
    m = ct.sample_system(ct.tf(OBS.measurement_filter[0].tolist(), OBS.measurement_filter[1].tolist()), DT, method="tustin") * (
        np.pi / 30
    )
    q = ct.sample_system(ct.tf(OBS.throttle_filter[0].tolist(), OBS.throttle_filter[1].tolist()), DT, method="tustin") * ct.tf(
        [1.0], [1.0, 0.0, 0.0, 0.0], DT
    )
    cp = ct.series(ct.parallel(ct.ss(c), ct.ss(m)), ct.feedback(ct.ss([], [], [], [[1.0]], DT), ct.ss(q), sign=1))
    ref = np.sort_complex(ct.poles(ct.feedback(ct.series(cp, pl.system()), 1)))
    assert mine.shape == ref.shape
    a, b = np.sort(np.abs(mine)), np.sort(np.abs(ref))
    # Same loop, two implementations.  Simple poles agree to 1e-13; multiple ones (Q's triple
    # pole, the delay chain's at z = 0) are split by round-off by ~eps^(1/3) = 6e-6 in either,
    # hence 1e-6 on the radii and 1e-5 at the origin.
    assert np.max(np.abs(a[a > 1e-3] - b[b > 1e-3])) < 1e-6
    assert np.all(a[a <= 1e-3] < 1e-5) and np.all(b[b <= 1e-3] < 1e-5) and np.sum(a <= 1e-3) == np.sum(b <= 1e-3)


def test_batched_frequency_response_equals_python_control() -> None:
    sys = _plant(13.0).system()
    w = np.geomspace(1e-2, 250.0, 300)
    ref = np.asarray(sys(np.exp(1j * w * DT))).ravel()
    assert np.max(np.abs(frequency_response(sys, w) - ref) / np.abs(ref)) < 1e-10


def test_pid_alone_is_stable_and_a_five_times_hotter_plant_is_flagged_unstable() -> None:
    ok = check_point(_plant(13.0), GAINS, [], throttle_deg=5.0, model_throttle_deg=5.0, ms_bound=2.5, on_grid=True)
    hot = check_point(_plant(65.0), GAINS, [], throttle_deg=5.0, model_throttle_deg=5.0, ms_bound=2.5, on_grid=True)
    assert ok.stable and not ok.flagged and ok.largest_pole_abs < 1.0
    assert not hot.stable and hot.flagged and hot.largest_pole_abs > 1.0


def test_schedule_is_checked_at_every_point_and_on_both_neighbours_between_them() -> None:
    plants = [_plant(13.0), _plant(8.0)]
    sched = GainSchedule((3.0, 5.0), (GAINS, PIDGains(0.008, 0.04, 0.0009, 0.01)))
    checks = check_schedule(plants, sched, [OBS, OBS], ms_bound=2.5)
    assert [c.throttle_deg for c in checks if c.on_grid] == [3.0, 5.0]
    between = [c for c in checks if not c.on_grid]
    assert sorted({c.throttle_deg for c in between}) == [3.5, 4.0, 4.5]
    assert sorted({c.model_throttle_deg for c in between}) == [3.0, 5.0]
    assert all(np.isfinite(c.ms) and c.ms >= 1.0 for c in checks)
