"""Staged limits: a ramp through a limit fires within its delay plus one sample, with each
reaction; an excursion shorter than the delay fires nothing; chunking does not matter.

Oracles: the monitor on synthetic rows whose crossing sample is known exactly, and the
session on the simulated bench, where the crossing is read off the recorded rows.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from engine_core.config import LiveConfig
from engine_core.live import LimitMonitor, LimitSpec, LiveSession
from engine_core.live.limits import delay_samples
from engine_core.plant import layout as L

DT = 1e-3


def rows_with(channel: int, values: np.ndarray, mode: int = L.MODE_SPEED) -> np.ndarray:
    rows = np.zeros((len(values), L.N_CHANNELS))
    rows[:, L.O_TIME] = np.arange(len(values)) * DT
    rows[:, channel] = values
    rows[:, L.O_MODE] = mode
    return rows


@pytest.mark.parametrize("delay_s", [0.0, 0.001, 0.05, 0.2])
@pytest.mark.parametrize("reaction", ["warn", "safe_state", "e_stop"])
def test_monitor_fires_exactly_after_the_delay(delay_s: float, reaction: str) -> None:
    # torque ramps 0 -> 300 Nm at 1 Nm per sample: above 280 from sample 281 on
    values = np.arange(600, dtype=float)
    mon = LimitMonitor([LimitSpec("engine_torque", 250.0, 280.0, delay_s, reaction)], DT)  # type: ignore[arg-type]
    alarms, firing = mon.scan(rows_with(L.O_TORQUE, values))
    need = delay_samples(delay_s, DT)
    trip = next(a for a in alarms if a.level == "trip")
    assert trip.time_s == pytest.approx((281 + need - 1) * DT)
    warn = next(a for a in alarms if a.level == "warning")
    assert warn.time_s == pytest.approx((251 + need - 1) * DT)
    if reaction == "warn":
        assert firing is None
    else:
        assert firing is not None and firing.index == 281 + need - 1 and firing.reaction == reaction


@settings(max_examples=40, deadline=None, derandomize=True)
@given(cuts=st.lists(st.integers(1, 599), max_size=8), delay_ms=st.integers(0, 120))
def test_firing_does_not_depend_on_chunking(cuts: list[int], delay_ms: int) -> None:
    values = 280.0 + 20.0 * np.sin(np.arange(600) * 0.03)  # in and out of the trip level
    rows = rows_with(L.O_TORQUE, values)
    spec = LimitSpec("engine_torque", 270.0, 290.0, delay_ms * 1e-3, "warn")
    whole = LimitMonitor([spec], DT)
    whole.scan(rows)
    chunked = LimitMonitor([spec], DT)
    edges = [0, *sorted(set(cuts)), 600]
    for a, b in itertools.pairwise(edges):
        chunked.scan(rows[a:b])
    key = [(a.level, a.time_s) for a in whole.alarms]
    assert key == [(a.level, a.time_s) for a in chunked.alarms]


def test_noise_shorter_than_the_delay_does_not_fire(rng: np.random.Generator) -> None:
    # bursts above the trip level of at most 49 samples, then back below: delay 50 samples
    values = np.full(20_000, 100.0)
    for start in rng.integers(0, 19_900, 150):
        values[start : start + int(rng.integers(1, 50))] = 400.0
    values[19_950:] = 100.0
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, values > 280, 0]) != 0).reshape(-1, 2), axis=1)
    if runs.max() >= 50:  # overlapping bursts: keep the oracle honest
        values = np.where(np.arange(20_000) % 100 < 40, values, 100.0)
    mon = LimitMonitor([LimitSpec("engine_torque", 250.0, 280.0, 0.05, "safe_state")], DT)
    alarms, firing = mon.scan(rows_with(L.O_TORQUE, values))
    assert firing is None and alarms == []


def test_speed_error_counts_only_in_speed_mode() -> None:
    mon = LimitMonitor([LimitSpec("speed_error", 100.0, 200.0, 0.0, "safe_state")], DT)
    alarms, firing = mon.scan(rows_with(L.O_SPEED_ERR, np.full(100, 500.0), mode=L.MODE_TORQUE))
    assert alarms == [] and firing is None


def speed_ramp_session(reaction: str, delay_s: float, noise_rpm: float = 0.0) -> tuple[LiveSession, np.ndarray]:
    cfg = LiveConfig(
        max_duration_s=60.0,
        seed=3,
        noise={"speed_noise_rpm": noise_rpm},
        dyno={"mode": "speed", "setpoint_rpm": 2000.0},
        test_limits=[{"name": "overspeed", "warning": 3000.0, "trip": 3500.0, "delay_s": delay_s, "reaction": reaction}],
    )
    s = LiveSession.start(cfg)
    s.advance(500)
    # unloaded (confirmed past the interlock): the engine runs up through 3500 rpm
    s.command(dyno_mode="torque", load_torque_nm=0.0, throttle_deg=30.0, confirm=True)
    for _ in range(40):
        s.advance(97)  # odd chunks: the reaction must not wait for a chunk boundary
    return s, s.rows()


@pytest.mark.parametrize("delay_s", [0.0, 0.05, 0.25])
@pytest.mark.parametrize("reaction", ["warn", "safe_state", "e_stop"])
def test_a_speed_ramp_trips_within_delay_plus_one_sample(reaction: str, delay_s: float) -> None:
    s, rows = speed_ramp_session(reaction, delay_s)
    meas = rows[:, L.O_SPEED_MEAS]
    first = int(np.flatnonzero(meas > 3500.0)[0])
    trips = [a for a in s.alarms if a.limit == "overspeed" and a.level == "trip"]
    assert len(trips) == 1
    fired = round(trips[0].time_s / DT)
    assert fired - first == delay_samples(delay_s, DT) - 1  # fired on the sample the delay is complete
    if reaction == "warn":
        assert s.state == "running"
        return
    reacted = fired + 1  # the next sample is in the safe state
    assert rows[reacted, L.O_THR_CMD] == 0.0 and rows[reacted - 1, L.O_THR_CMD] > 0.0
    assert int(rows[reacted, L.O_FLAGS]) & L.FLAG_FUEL_CUT
    # an e-stop switches the dyno off; a trip brakes, unless the speed is above where the dyno can brake within
    # its current clamp (then it coasts with the dyno off down to there first)
    above = rows[reacted - 1, L.O_SPEED] >= s.braking_limit_rpm()
    expected_mode = L.MODE_OFF if reaction == "e_stop" or above else L.MODE_SPEED
    assert rows[reacted, L.O_MODE] == expected_mode
    assert s.state == "safe" and s.safe_cause == ("e_stopped" if reaction == "e_stop" else "tripped")
    assert (reacted - first) * DT <= delay_s + DT + 1e-12


def test_encoder_noise_across_the_level_but_shorter_than_the_delay_does_not_trip() -> None:
    # the setpoint sits 30 rpm under the trip level with 15 rpm of encoder noise: single samples
    # cross (p ~ 2 % each), 100 consecutive ones (the 0.1 s delay) practically never do
    cfg = LiveConfig(
        max_duration_s=60.0,
        seed=11,
        noise={"speed_noise_rpm": 15.0},
        dyno={"mode": "speed", "setpoint_rpm": 3470.0},
        initial={"speed_rpm": 3470.0},
        test_limits=[{"name": "overspeed", "warning": 3450.0, "trip": 3500.0, "delay_s": 0.1, "reaction": "safe_state"}],
    )
    s = LiveSession.start(cfg)
    rows = s.advance(10_000)
    assert (rows[:, L.O_SPEED_MEAS] > 3500.0).sum() > 50  # the noise does cross the level
    assert s.state == "running" and not [a for a in s.alarms if a.level == "trip"]
