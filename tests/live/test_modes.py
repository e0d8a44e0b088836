"""The mode pairs n/T and T/n of a live session: steady states, bumpless switches, refusals, trips.

Oracles: the set-points themselves (integral action removes the steady error), the shaft's
torque balance ``T_engine = T_load + B w`` in steady state (paper Eq. 4), the plant's own
steady state at a throttle (``engine_steady_state``), and bit-for-bit replay.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from engine_core.config import LiveConfig, SequenceConfig, SequenceStep
from engine_core.errors import ConfigError
from engine_core.live import LiveSession, replay
from engine_core.live.envelope import engine_torque_envelope_nm
from engine_core.live.sequence import SequenceRunner, run_sequence
from engine_core.plant import layout as L
from engine_core.plant.params import BenchParams
from engine_core.units import RPM_PER_RAD_S
from tests.live.conftest import engine_control

#: Shaft friction of the default plant [Nm s/rad] (Table 3), for the torque balance.
B_NMS_PER_RAD = BenchParams().shaft.friction_nms_per_rad
#: Largest throttle-command step [deg] from one sample to the next in the 100 ms after a switch.
#: Before a switch the bench is in steady state (no noise), so the command moves by less than
#: 1e-3 deg per sample; a switch that re-initialised a controller off the present throttle would
#: jump by degrees (the speed PID's rate limit alone allows 0.2 deg per sample).
BUMP_BOUND_DEG = 0.02


def start(models: list[dict[str, Any]], **ec: Any) -> LiveSession:
    cfg = LiveConfig(
        kind="live", seed=3, initial={"throttle_deg": 5.0, "speed_rpm": 2000.0}, engine_control=engine_control(models, **ec)
    )
    return LiveSession.start(cfg)


def tail_mean(rows: np.ndarray, channel: int, seconds: float = 1.0) -> float:
    return float(rows[-round(seconds / 1e-3) :, channel].mean())


def largest_step_after(rows: np.ndarray, k: int, n: int = 100) -> float:
    """Largest sample-to-sample change of the throttle command from sample k - 1 to k + n."""
    return float(np.max(np.abs(np.diff(rows[k - 1 : k + n, L.O_THR_CMD]))))


def test_n_t_holds_the_engine_torque_at_its_setpoint_and_the_dyno_the_speed(stored_models: list[dict[str, Any]]) -> None:
    s = start(stored_models)
    s.advance(500)
    s.command(engine_mode="torque", engine_torque_nm=80.0)
    assert s.demand.mode_pair == "n/T"
    rows = s.advance(6000)
    # oracle: the PI's integral removes the steady error; noise-free, settled within 6 s (Ms 1.5)
    assert tail_mean(rows, L.O_TORQUE) == pytest.approx(80.0, abs=0.2)
    assert np.ptp(rows[-1000:, L.O_TORQUE]) < 0.5
    assert tail_mean(rows, L.O_SPEED) == pytest.approx(2000.0, abs=2.0)  # the dyno's speed control
    # the throttle it takes is the plant's own: 80 Nm lies between the steady states at 7 and 9 deg
    thr = tail_mean(rows, L.O_THR_CMD)
    assert 5.0 < thr < 12.0


@pytest.mark.parametrize("kind", ["fixed_pid", "gain_scheduled", "gain_scheduled_dob", "tuned"])
def test_t_n_holds_the_speed_under_a_load(stored_models: list[dict[str, Any]], kind: str) -> None:
    extra: dict[str, Any] = {"speed_controller": kind}
    if kind == "tuned":  # gains as the tuner saves them (slower than the Ms 1.5 tuning: hand-set)
        extra["gains"] = [
            {"throttle_deg": 5.0, "kp_deg_per_rpm": 0.01, "ki_deg_per_rpm_s": 0.05},
            {"throttle_deg": 10.0, "kp_deg_per_rpm": 0.02, "ki_deg_per_rpm_s": 0.1},
        ]
    s = start(stored_models, **extra)
    s.advance(500)
    s.command(dyno_mode="torque", engine_mode="speed", load_torque_nm=50.0, setpoint_rpm=2100.0)
    assert s.demand.mode_pair == "T/n"
    rows = s.advance(15_000)
    assert tail_mean(rows, L.O_SPEED) == pytest.approx(2100.0, abs=1.0)
    assert np.ptp(rows[-1000:, L.O_SPEED]) < 2.0
    # oracle: torque balance of the shaft in steady state, T_e = T_load + B w (Eq. 4)
    balance = 50.0 + B_NMS_PER_RAD * 2100.0 / RPM_PER_RAD_S
    assert tail_mean(rows, L.O_TORQUE) == pytest.approx(balance, abs=0.5)
    assert tail_mean(rows, L.O_LOAD) == 50.0


def test_every_switch_is_bumpless_and_logged_with_who_did_it(stored_models: list[dict[str, Any]]) -> None:
    s = start(stored_models, speed_controller="gain_scheduled_dob")
    s.advance(1000)
    chain: list[tuple[str, dict[str, Any]]] = [
        ("n/T", {"engine_mode": "torque"}),
        ("T/n", {"dyno_mode": "torque", "engine_mode": "speed"}),
        ("T/α", {"engine_mode": "throttle"}),
        ("n/α", {"dyno_mode": "speed"}),
        ("T/n", {"dyno_mode": "torque", "engine_mode": "speed"}),
        ("n/T", {"dyno_mode": "speed", "engine_mode": "torque"}),
        ("n/α", {"engine_mode": "throttle"}),
    ]
    for pair, cmd in chain:
        k = s.step
        s.command(by="alice", **cmd)
        assert s.demand.mode_pair == pair
        rows = s.advance(2000)
        all_rows = s.rows()
        assert largest_step_after(all_rows, k) < BUMP_BOUND_DEG, pair
        # the dyno's torque does not jump either (a switch into torque control holds what it absorbs)
        assert abs(all_rows[k, L.O_T_DYNO] - all_rows[k - 1, L.O_T_DYNO]) < 1.0, pair
        assert len(rows) == 2000
    modes = [e for e in s.events if e["kind"] == "mode"]
    assert [e["message"].split(" -> ")[1].split()[0] for e in modes] == [p for p, _ in chain]
    assert all(e["by"] == "alice" and e["message"].startswith("alice: mode ") for e in modes)
    # nothing moved: the operating point is the start's, to the settling of the loops
    assert tail_mean(s.rows(), L.O_SPEED) == pytest.approx(2000.0, abs=1.0)


def test_set_points_ramp_at_the_live_ramp_rates(stored_models: list[dict[str, Any]]) -> None:
    s = start(stored_models)
    s.advance(200)
    s.set_ramps(s.ramps.model_copy(update={"torque_nm_per_s": 20.0, "speed_rpm_per_s": 100.0}))
    s.command(engine_mode="torque", engine_torque_nm=70.0)
    t0 = s.bench.operating_point.engine_torque_nm
    rows = s.advance(500)
    # after 0.5 s the reference has moved 10 Nm; a type-1 loop follows a ramp with the lag rate / Kv,
    # Kv = ki G(0) >= 0.47 deg/(Nm s) x 10 Nm/deg (the 5-10 deg static gains): at most 4.3 Nm behind
    assert t0 + 10.0 - 4.3 < rows[-1, L.O_TORQUE] < t0 + 10.0 + 0.5
    rows = s.advance(3000)
    assert tail_mean(rows, L.O_TORQUE) == pytest.approx(70.0, abs=0.3)
    s.command(dyno_mode="torque", engine_mode="speed", setpoint_rpm=2200.0)
    rows = s.advance(1000)
    assert rows[-1, L.O_SETPOINT] == pytest.approx(rows[0, L.O_SETPOINT] + 100.0, abs=0.2)  # the recorded reference


def test_commands_outside_a_mode_are_refused_naming_the_field(stored_models: list[dict[str, Any]]) -> None:
    plain = LiveSession.start(LiveConfig(kind="live"))
    with pytest.raises(ConfigError) as exc:
        plain.command(engine_mode="torque")
    assert exc.value.field == "engine_mode" and "engine_control" in exc.value.message
    s = start(stored_models)
    s.advance(10)
    with pytest.raises(ConfigError) as exc:
        s.command(engine_mode="speed")  # dyno speed with engine speed: not a pair
    assert exc.value.field == "engine_mode" and "not a mode pair" in exc.value.message
    with pytest.raises(ConfigError) as exc:
        s.command(dyno_mode="off", engine_mode="torque")
    assert exc.value.field == "engine_mode"
    hi = s.allowed_ranges()["engine_torque_nm"][1]  # what the dyno absorbs at 2000 rpm (the engine could give more)
    assert hi < engine_torque_envelope_nm(BenchParams(), 2000.0)[1]
    with pytest.raises(ConfigError) as exc:
        s.command(engine_mode="torque", engine_torque_nm=hi + 1.0)
    assert exc.value.field == "engine_torque_nm" and f"{hi:.1f}" in exc.value.message and "2000 rpm" in exc.value.message
    with pytest.raises(ConfigError) as exc:
        s.command(engine_torque_nm=50.0)  # still n/α
    assert exc.value.field == "engine_torque_nm"
    s.command(engine_mode="torque")
    with pytest.raises(ConfigError) as exc:
        s.command(throttle_deg=10.0)
    assert exc.value.field == "throttle_deg"
    assert s.demand.mode_pair == "n/T"  # refused commands changed nothing


def test_the_torque_envelope_is_the_plants_steady_state() -> None:
    lo, hi = engine_torque_envelope_nm(BenchParams(), 2000.0)
    # oracle: the default plant's steady states (plant.md §4a): negative (pumping + friction) when
    # closed, and the 249 Nm of full throttle at 2500 rpm is of the same order at 2000 rpm
    assert lo < 0.0 < 200.0 < hi < 300.0


def test_the_n_t_set_point_range_is_what_the_dyno_can_absorb_at_the_present_speed(stored_models: list[dict[str, Any]]) -> None:
    """Found by the test engineer: 150 Nm at 2000 rpm was offered and accepted, then tripped the dyno's current limit."""
    s = start(stored_models)
    s.advance(100)
    lo, hi = s.allowed_ranges()["engine_torque_nm"]
    load_lo, load_hi = s.allowed_ranges()["load_torque_nm"]
    env_lo, env_hi = engine_torque_envelope_nm(BenchParams(), float(s.rows()[-1, L.O_SPEED]))
    assert hi == pytest.approx(min(env_hi, load_hi)) and hi < env_hi  # the dyno, not the engine, bounds it here
    assert lo == pytest.approx(max(env_lo, load_lo))
    with pytest.raises(ConfigError) as exc:
        s.command(engine_mode="torque", engine_torque_nm=150.0)
    assert exc.value.field == "engine_torque_nm"


def test_a_trip_in_n_t_goes_to_the_safe_state_and_a_reset_runs_again(stored_models: list[dict[str, Any]]) -> None:
    s = start(stored_models)
    s.set_limit(s.config.test_limits[1].model_copy(update={"warning": 50.0, "trip": 60.0, "delay_s": 0.1}))
    s.advance(100)
    s.command(engine_mode="torque", engine_torque_nm=75.0)  # within what the dyno absorbs at 2000 rpm (about 90 Nm)
    s.advance(5000)
    assert s.state == "safe" and "engine_torque trip" in s.safe_detail
    trip = next(a for a in s.alarms if a.level == "trip")
    rows = s.rows()
    after = rows[rows[:, L.O_TIME] > trip.time_s]
    assert np.all(after[:, L.O_THR_CMD] == 0.0)  # throttle closed in the safe state, whatever the mode was
    s.advance(20_000)
    s.reset(acknowledge=True)
    assert s.demand.mode_pair == "n/α" and s.demand.throttle_deg == 0.0
    s.command(engine_mode="torque", engine_torque_nm=20.0)  # the modes work again after the reset
    rows = s.advance(6000)
    assert tail_mean(rows, L.O_TORQUE) == pytest.approx(20.0, abs=0.3)


def test_an_emergency_stop_in_t_n_closes_the_throttle(stored_models: list[dict[str, Any]]) -> None:
    s = start(stored_models)
    s.advance(100)
    s.command(dyno_mode="torque", engine_mode="speed", load_torque_nm=40.0)
    s.advance(1000)
    k = s.step
    s.emergency_stop(by="bob")
    rows = s.advance(1000)
    assert s.state == "safe" and np.all(rows[:, L.O_THR_CMD] == 0.0) and np.all(rows[:, L.O_MODE] == L.MODE_OFF)
    assert s.rows()[k - 1, L.O_THR_CMD] > 1.0


def test_the_speed_error_limit_watches_the_engines_speed_control_in_t_n(stored_models: list[dict[str, Any]]) -> None:
    s = start(stored_models)
    s.set_limit(s.config.test_limits[-1].model_copy(update={"warning": 5.0, "trip": 20.0, "delay_s": 0.05}))  # speed_error, warn
    s.advance(100)
    s.command(dyno_mode="torque", engine_mode="speed")  # the dyno holds the torque it absorbs: no load step
    s.advance(3000)
    assert not [a for a in s.alarms if a.limit == "speed_error"]  # bumpless: the speed stayed within 5 rpm
    s.command(load_torque_nm=80.0)  # a 50 Nm load step: the speed dips far below the reference
    rows = s.advance(3000)
    dip = float(np.max(rows[:, L.O_SETPOINT] - rows[:, L.O_SPEED_MEAS]))
    levels = {a.level for a in s.alarms if a.limit == "speed_error"}
    assert dip > 20.0 and levels == {"warning", "trip"}
    assert s.state == "running"  # the reaction is warn


def test_a_session_with_mode_switches_replays_bit_for_bit(stored_models: list[dict[str, Any]], rng: np.random.Generator) -> None:
    cfg = LiveConfig(
        kind="live",
        seed=5,
        noise={"speed_noise_rpm": 0.5},
        initial={"throttle_deg": 5.0, "speed_rpm": 2000.0},
        engine_control=engine_control(stored_models, speed_controller="gain_scheduled_dob"),
    )
    s = LiveSession.start(cfg)
    for cmd in (
        {"engine_mode": "torque", "engine_torque_nm": 70.0},
        {"dyno_mode": "torque", "engine_mode": "speed", "setpoint_rpm": 2050.0},
        {"load_torque_nm": 30.0},
        {"engine_mode": "throttle", "throttle_deg": 6.0},
    ):
        s.advance(int(rng.integers(300, 1500)))  # ticks of any length
        s.command(**cmd)
    while s.step < 8000:
        s.advance(int(rng.integers(1, 700)))
    again = replay(cfg, s.log, until_step=s.step)
    assert np.array_equal(again.rows(), s.rows())


def sequence_steps() -> list[dict[str, Any]]:
    return [
        {"label": "n/α 2000 rpm", "setpoint_rpm": 2000.0, "throttle_deg": 6.0, "dwell_s": 2.0, "record_s": 1.0},
        {"label": "n/T 70 Nm", "engine_mode": "torque", "engine_torque_nm": 70.0, "dwell_s": 4.0, "record_s": 1.0},
        {"label": "n/T 40 Nm", "engine_mode": "torque", "engine_torque_nm": 40.0, "dwell_s": 4.0, "record_s": 1.0},
        {
            "label": "T/n 2100 rpm at 40 Nm",
            "dyno_mode": "torque",
            "engine_mode": "speed",
            "setpoint_rpm": 2100.0,
            "load_torque_nm": 40.0,
            "settle": {"band_rpm": 2.0, "hold_s": 0.5, "timeout_s": 10.0},
            "dwell_s": 2.0,
            "record_s": 1.0,
        },
        {
            "label": "T/n 2100 rpm at 60 Nm",
            "dyno_mode": "torque",
            "engine_mode": "speed",
            "load_torque_nm": 60.0,
            "settle": {"band_rpm": 2.0, "hold_s": 0.5, "timeout_s": 10.0},
            "dwell_s": 2.0,
            "record_s": 1.0,
        },
    ]


def test_a_sequence_of_n_t_and_t_n_steps_runs_live_and_as_batch_alike(
    stored_models: list[dict[str, Any]], rng: np.random.Generator
) -> None:
    cfg = SequenceConfig(
        kind="sequence",
        seed=2,
        noise={"speed_noise_rpm": 0.5},
        initial={"throttle_deg": 6.0, "speed_rpm": 2000.0},
        engine_control=engine_control(stored_models),  # type: ignore[arg-type]
        sequence=sequence_steps(),  # type: ignore[arg-type]
    )
    batch, batch_runner = run_sequence(cfg)
    assert batch_runner.state == "completed", batch_runner.reason
    live = LiveSession.start(cfg.model_copy(update={"kind": "live"}), by="sequence")
    runner = SequenceRunner(live, list(cfg.sequence))
    while runner.state == "running":
        runner.advance(int(rng.integers(1, 400)))  # the live loop's ticks, of any length
    assert np.array_equal(live.rows(), batch.rows())  # the same samples, bit for bit
    assert runner.points == batch_runner.points
    points = {p.label: p for p in runner.points}
    assert points["n/T 70 Nm"].mean["engine_torque_nm"] == pytest.approx(70.0, abs=0.3)
    assert points["n/T 40 Nm"].mean["engine_torque_nm"] == pytest.approx(40.0, abs=0.3)
    for label, load in (("T/n 2100 rpm at 40 Nm", 40.0), ("T/n 2100 rpm at 60 Nm", 60.0)):
        p = points[label]
        assert p.mean["speed_rpm"] == pytest.approx(2100.0, abs=1.0)
        assert p.mean["engine_torque_nm"] == pytest.approx(load + B_NMS_PER_RAD * 2100.0 / RPM_PER_RAD_S, abs=0.5)
    assert all(math.isfinite(v) for p in runner.points for v in p.mean.values())


def test_sequence_steps_and_start_documents_check_their_mode_pairs() -> None:
    with pytest.raises(ValueError, match="not a mode pair"):
        SequenceStep(dyno_mode="torque", engine_mode="torque")
    with pytest.raises(ValueError, match="engine_torque_nm is the set-point"):
        SequenceStep(engine_torque_nm=50.0)
    with pytest.raises(ValueError, match="throttle_deg is held"):
        SequenceStep(engine_mode="torque", throttle_deg=5.0)
    SequenceStep(dyno_mode="torque", engine_mode="speed", settle={"band_rpm": 5.0})  # a settle on the engine's speed
    with pytest.raises(ValueError, match="needs engine_control"):
        SequenceConfig(kind="sequence", sequence=[{"engine_mode": "torque"}])  # type: ignore[list-item]
    with pytest.raises(ValueError, match=r"engine_control\.mode"):
        LiveConfig(kind="live", dyno={"mode": "speed"}, engine_control={"mode": "speed"})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="tuner's saved gains"):
        LiveConfig(kind="live", engine_control={"speed_controller": "tuned"})  # type: ignore[arg-type]
    heavy = {"shaft": {"inertia_kgm2": 0.5}}
    cfg = LiveConfig(kind="live", plant=heavy, engine_control={})  # type: ignore[arg-type]
    assert cfg.engine_control is not None and cfg.engine_control.plant == cfg.plant  # designed on the session's plant
    assert LiveConfig.model_validate(cfg.model_dump(mode="json")) == cfg  # the stored document parses back
    with pytest.raises(ValueError, match="differs from the session's plant"):
        LiveConfig(kind="live", plant=heavy, engine_control={"plant": {}})  # type: ignore[arg-type]


def test_stored_models_of_the_engine_control_are_checked_naming_the_entry(stored_models: list[dict[str, Any]]) -> None:
    from engine_core.stored_models import check_stored_models

    tf_only = [m for m in stored_models if m["method"] == "tf" and m["operating_point"]["throttle_deg"] == 5.0]
    cfg = LiveConfig(kind="live", engine_control={"schedule_throttle_deg": [5.0], "model_ids": ["a"], "models": tf_only})  # type: ignore[arg-type]
    with pytest.raises(ConfigError) as exc:
        check_stored_models(cfg)
    assert exc.value.field == "engine_control.model_ids" and "SS and a TF model" in exc.value.message
