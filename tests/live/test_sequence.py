"""Test sequences on the session: exact step boundaries whatever the chunking, stationary
points against the steady state, settle timeout, pause, skip and abort on a trip."""

from __future__ import annotations

import numpy as np
import pytest

from engine_core.config import SequenceConfig
from engine_core.live import LiveSession
from engine_core.live.sequence import SequenceRunner, run_sequence
from engine_core.plant import layout as L
from engine_core.plant.bench import Bench


def sweep(**extra: object) -> SequenceConfig:
    steps = [
        {
            "label": f"{n} rpm",
            "dyno_mode": "speed",
            "setpoint_rpm": n,
            "throttle_deg": 8.0,
            "ramps": {"speed_rpm_per_s": 1000.0},
            "settle": {"band_rpm": 5.0, "hold_s": 0.5, "timeout_s": 10.0},
            "dwell_s": 1.5,
            "record_s": 1.0,
        }
        for n in (1500.0, 2000.0, 2500.0, 3000.0, 3500.0)
    ]
    return SequenceConfig(seed=4, noise={"speed_noise_rpm": 0.5}, sequence=steps, **extra)  # type: ignore[arg-type]


def test_a_speed_sweep_records_stationary_points_at_the_steady_state() -> None:
    session, runner = run_sequence(sweep())
    assert runner.state == "completed" and session.status == "succeeded"
    assert [p.step for p in runner.points] == [1, 2, 3, 4, 5]
    for p in runner.points:
        target = float(p.label.split()[0])
        # oracle: the plant's own steady state at that speed and throttle (engine_steady_state)
        steady = Bench(throttle_deg=8.0, speed_rpm=target).operating_point.engine_torque_nm
        assert p.mean["speed_rpm"] == pytest.approx(target, abs=5.0)  # the settle band
        assert p.mean["engine_torque_nm"] == pytest.approx(steady, abs=0.5)  # held 1.5 s: settled to < 0.5 Nm
        assert p.std["speed_measured_rpm"] == pytest.approx(0.5, rel=0.35)  # the encoder noise, as configured
        assert p.t1_s - p.t0_s == pytest.approx(1.0 - 1e-3)


def test_live_chunking_gives_the_batch_samples_bit_for_bit(rng: np.random.Generator) -> None:
    batch, batch_runner = run_sequence(sweep())
    live = LiveSession.start(sweep(), by="sequence")
    runner = SequenceRunner(live, list(sweep().sequence))
    while runner.state == "running":
        runner.advance(int(rng.integers(1, 400)))  # the live loop's ticks, of any length
    live.complete(runner.reason)
    assert np.array_equal(live.rows(), batch.rows())
    assert runner.points == batch_runner.points


def test_pause_holds_the_step_clock_and_skip_moves_on() -> None:
    cfg = sweep()
    s = LiveSession.start(cfg, by="sequence")
    runner = SequenceRunner(s, list(cfg.sequence))
    runner.advance(1000)
    s.pause()
    runner.advance(3000)  # paused: the bench holds, the step does not progress
    assert runner.index == 0 and s.state == "paused"
    s.resume()
    runner.skip()
    runner.advance(1)
    assert runner.index == 1 and s.demand.setpoint_rpm == 2000.0
    assert any("skipped" in e["message"] for e in s.events)


def test_a_settle_timeout_fails_the_sequence() -> None:
    cfg = SequenceConfig(
        sequence=[
            {
                "dyno_mode": "speed",
                "setpoint_rpm": 2000.0,
                "throttle_deg": 5.0,
                "settle": {"band_rpm": 0.01, "hold_s": 1.0, "timeout_s": 2.0},
            }
        ],
        noise={"speed_noise_rpm": 2.0},
    )
    session, runner = run_sequence(cfg)
    assert runner.state == "failed" and "within the 2 s timeout" in runner.reason
    assert session.status == "stopped"


def test_a_trip_aborts_the_sequence() -> None:
    cfg = SequenceConfig(sequence=[{"dyno_mode": "off", "throttle_deg": 40.0, "dwell_s": 10.0}], safe_state={"tail_s": 1.0})
    session, runner = run_sequence(cfg)
    assert runner.state == "aborted" and "safe" in runner.reason
    assert session.status == "tripped"
    assert session.rows()[-1, L.O_THR_CMD] == 0.0


def test_a_batch_sequence_reports_progress_and_can_be_cancelled() -> None:
    """Found in review: a batch sequence ran without progress (0 % until its end) and could not be cancelled.
    Oracle: the same samples as an uncancelled run up to the cancel, and progress that only grows to 1."""
    from engine_core.runs import execute

    seen: list[float] = []
    done = execute(sweep(), on_progress=lambda f, _msg: seen.append(f))
    assert done.status == "succeeded" and seen and seen == sorted(seen) and seen[-1] == 1.0
    polls = iter([False, True])  # cancelled after the first 10 s advance (the sweep takes about 16 s)
    cut = execute(sweep(), should_cancel=lambda: next(polls, True))
    assert cut.status == "cancelled" and "cancel" in cut.reason
    n = len(cut.channels["time_s"])
    assert 0 < n < len(done.channels["time_s"])
    assert np.array_equal(cut.channels["speed_rpm"][: n - 1], done.channels["speed_rpm"][: n - 1])
