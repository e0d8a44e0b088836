"""Units: the bench's fixed rate, the rpm <-> rad/s factor, and units from channel names.

Every channel name ends in its unit (``speed_rpm``, ``torque_nm``).  The constants here are
the one definition of each; modules import them rather than writing ``1e-3`` or ``30 / pi``.
"""

from __future__ import annotations

import math

#: The bench's fixed control and sampling period [s] (1 kHz).
CONTROL_PERIOD_S = 1e-3
#: The bench's control and sampling rate [Hz].
CONTROL_RATE_HZ = 1.0 / CONTROL_PERIOD_S
#: Nyquist frequency of the control rate [Hz].
NYQUIST_HZ = CONTROL_RATE_HZ / 2.0
#: rpm per rad/s (``speed_rpm = speed_rad_s * RPM_PER_RAD_S``).
RPM_PER_RAD_S = 30.0 / math.pi
#: rad/s per rpm.
RAD_S_PER_RPM = math.pi / 30.0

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
