"""Run-config validation (field named, range given) and bit-for-bit reproducibility."""

from __future__ import annotations

import numpy as np
import pytest

from engine_core.config import parse_run_config
from engine_core.errors import ConfigError
from engine_core.simulation import simulate_bench

CHIRP_NOISY = {
    "kind": "bench",
    "duration_s": 3.0,
    "throttle": {"type": "chirp", "offset_deg": 5.0, "amplitude_deg": 1.0, "start_hz": 0.1, "end_hz": 10.0, "duration_s": 2.5},
    "noise": {"speed_noise_rpm": 0.5, "flange_noise_nm": 0.3},
    "seed": 3,
}


def test_same_config_and_seed_give_identical_results() -> None:
    a = simulate_bench(parse_run_config(CHIRP_NOISY))
    b = simulate_bench(parse_run_config(CHIRP_NOISY), chunk_s=0.037)  # chunking must not matter
    for name in a.channels:
        assert np.array_equal(a.channels[name], b.channels[name]), name
    c = simulate_bench(parse_run_config({**CHIRP_NOISY, "seed": 4}))
    assert not np.array_equal(a.channels["speed_measured_rpm"], c.channels["speed_measured_rpm"])


@pytest.mark.parametrize(
    ("doc", "field", "fragment"),
    [
        ({"duration_s": -1.0}, "duration_s", "greater than 0"),
        ({"throttle": {"type": "constant", "value_deg": 95.0}}, "throttle.value_deg", "90"),
        ({"throttle": {"type": "chirp", "end_hz": 600.0}}, "throttle.end_hz", "500"),
        ({"duration_s": float("nan")}, "duration_s", "finite"),
        ({"duration_s": 5000.0}, "duration_s", "maximum run duration"),
        ({"throttle": {"type": "chirp", "offset_deg": 1.0, "amplitude_deg": 2.0}}, "throttle.offset_deg", "0-90"),
        ({"limits": {"overspeed_warning_rpm": 6500.0}}, "limits.overspeed_warning_rpm", "below"),
        ({"dyno": {"mode": "brake"}}, "dyno.mode", "speed"),
        ({"bogus": 1}, "bogus", "not permitted"),
    ],
)
def test_invalid_configs_name_the_field(doc: dict, field: str, fragment: str) -> None:
    with pytest.raises(ConfigError) as exc:
        parse_run_config({"kind": "bench", **doc}, max_duration_s=600.0)
    assert exc.value.field == field
    assert fragment in exc.value.message


def test_unknown_kind_is_rejected() -> None:
    with pytest.raises(ConfigError) as exc:
        parse_run_config({"kind": "teleport"})
    assert exc.value.field == "kind"
    assert "bench" in exc.value.message
    assert isinstance(exc.value, ValueError)


@pytest.mark.parametrize(
    ("doc", "field", "fragment"),
    [
        ({"kind": "identification", "decimate_to_hz": 20.0}, "excitation.end_hz", "0.4 x decimate_to_hz"),
        ({"kind": "validation", "sequences": []}, "user_steps", "nothing to validate"),
        ({"kind": "cruise", "schedule_throttle_deg": [5.0, 3.0]}, "schedule_throttle_deg", "increase"),
        ({"kind": "cruise", "load": {"type": "constant", "torque_nm": 120.0}}, "load", "94.5"),
    ],
)
def test_cross_field_errors_name_the_field(doc: dict, field: str, fragment: str) -> None:
    with pytest.raises(ConfigError) as exc:
        parse_run_config(doc)
    assert exc.value.field == field
    assert fragment in exc.value.message


def test_review_regressions_on_config_paths_and_limits() -> None:
    """Union tags equal to a field name, run-length caps of studies, live-session rules."""
    with pytest.raises(ConfigError) as exc:
        parse_run_config({"kind": "bench", "throttle": {"type": "steps", "steps": [[1.0]]}})
    assert exc.value.field == "throttle.steps.0.1"
    with pytest.raises(ConfigError) as exc:
        parse_run_config({"kind": "validation", "sequences": [], "user_steps": [[80000.0, 50.0]]}, max_duration_s=600.0)
    assert exc.value.field == "user_steps" and "maximum run duration" in exc.value.message
    with pytest.raises(ConfigError) as exc:
        parse_run_config({"kind": "live", "dyno": {"events": [{"time_s": 1.0, "mode": "off"}]}})
    assert exc.value.field == "dyno.events"
    with pytest.raises(ConfigError) as exc:
        parse_run_config({"kind": "bench", "throttle": {"type": "chirp", "end_hz": 500.0}})
    assert exc.value.field == "throttle.end_hz"  # Nyquist itself is not below Nyquist


def test_live_load_command_is_checked_against_the_dyno_envelope() -> None:
    from engine_core.live import LiveSession

    s = LiveSession.start(
        parse_run_config({"kind": "live", "dyno": {"mode": "torque", "load": {"type": "constant", "torque_nm": 20.0}}})
    )
    assert s.demand.load_torque_nm == 20.0  # the profile's value at t = 0 is the starting load
    with pytest.raises(ConfigError) as exc:
        s.command(load_torque_nm=120.0)
    # 98 % of the 449 A dyno_current trip times Kt (0.21 Nm/A): a held load stays under the trip, not at the 450 A clamp
    assert exc.value.field == "load_torque_nm" and "-92.4 to 92.4" in exc.value.message, exc.value.message


@pytest.mark.parametrize(
    ("doc", "field", "suggestion"),
    [
        # found in review: a live document's duration_s was answered "did you mean 'duration_s'?"
        ({"kind": "live", "duration_s": 5}, "duration_s", "max_duration_s"),
        ({"kind": "bench", "duraton_s": 5}, "duraton_s", "duration_s"),
        # a name without its unit suffix: the field of that object that carries it
        ({"kind": "cruise", "plant": {"shaft": {"inertia": 0.15}}}, "plant.shaft.inertia", "inertia_kgm2"),
    ],
)
def test_an_unknown_field_is_matched_against_the_fields_of_its_own_object(doc: dict, field: str, suggestion: str) -> None:
    with pytest.raises(ConfigError) as exc:
        parse_run_config(doc)
    assert exc.value.field == field and f"did you mean {suggestion!r}?" in str(exc.value), str(exc.value)
