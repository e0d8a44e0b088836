"""Units from channel names: every name ends in its unit (``speed_rpm``, ``torque_nm``)."""

from __future__ import annotations

_SUFFIXES = (
    ("_rpm", "rpm"),
    ("_nm", "Nm"),
    ("_deg", "deg"),
    ("_kpa", "kPa"),
    ("_gps", "g/s"),
    ("_a", "A"),
    ("_v", "V"),
    ("_hz", "Hz"),
    ("_s", "s"),
)


def unit_from_name(name: str) -> str:
    """The unit a channel name carries by its suffix, ``"-"`` if none."""
    for suffix, unit in _SUFFIXES:
        if name.endswith(suffix):
            return unit
    return "-"
