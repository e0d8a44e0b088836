"""engine_core.units: the one rate and the one rpm factor, and units read off channel names."""

from __future__ import annotations

import math

import pytest

from engine_core import CHANNELS, unit_from_name
from engine_core.units import CONTROL_PERIOD_S, CONTROL_RATE_HZ, NYQUIST_HZ, RAD_S_PER_RPM, RPM_PER_RAD_S


def test_rate_and_speed_factors_are_consistent() -> None:
    assert CONTROL_PERIOD_S * CONTROL_RATE_HZ == 1.0 and NYQUIST_HZ == 500.0
    assert pytest.approx(1.0, rel=1e-15) == RPM_PER_RAD_S * RAD_S_PER_RPM
    assert pytest.approx(2000 * 2 * math.pi / 60) == 2000 * RAD_S_PER_RPM  # 2000 rpm = 209.44 rad/s


@pytest.mark.parametrize(
    ("name", "unit"),
    [
        ("speed_rpm", "rpm"),
        ("engine_torque_nm", "Nm"),
        ("throttle_deg", "deg"),
        ("manifold_pressure_kpa", "kPa"),
        ("dyno_current_a", "A"),
        ("time_s", "s"),
        ("flags", "-"),
    ],
)
def test_unit_from_name(name: str, unit: str) -> None:
    assert unit_from_name(name) == unit


def test_every_channel_unit_matches_its_name() -> None:
    for name, unit in CHANNELS:
        if unit_from_name(name) != "-":
            assert unit_from_name(name) == unit, name
