"""Staged limits and the alarm list of a live session.

A :class:`LimitSpec` watches one channel with a warning and a trip level, a delay and a
reaction.  :class:`LimitMonitor` evaluates every limit sample by sample over a block of
rows, carrying the count of consecutive exceeding samples across blocks, so a limit
fires on the same sample however the rows are chunked: the first sample at which the
level has been exceeded for ``delay_s`` (``ceil(delay_s / dt_s)`` samples, at least one).
A single noisy sample, or any excursion shorter than the delay, fires nothing.

Alarms are episodes: one :class:`Alarm` per crossing of a level that lasted the delay;
it records the value and level that fired it and, later, when the channel came back and
who acknowledged it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from engine_core.plant import layout as L

LimitName = Literal[
    "overspeed",
    "underspeed",
    "engine_torque",
    "dyno_current",
    "dyno_voltage",
    "manifold_pressure",
    "boost_pressure",
    "speed_error",
]
Reaction = Literal["warn", "safe_state", "e_stop"]
AlarmLevel = Literal["warning", "trip", "clamp"]

#: What each limit watches: channel, sense (``above``, ``below``, ``abs`` = |value| above) and unit.
LIMIT_CHANNELS: dict[str, tuple[str, Literal["above", "below", "abs"], str]] = {
    "overspeed": ("speed_measured_rpm", "above", "rpm"),
    "underspeed": ("speed_measured_rpm", "below", "rpm"),
    "engine_torque": ("engine_torque_nm", "above", "Nm"),
    "dyno_current": ("dyno_current_a", "abs", "A"),
    "dyno_voltage": ("dyno_voltage_v", "abs", "V"),
    "manifold_pressure": ("manifold_pressure_kpa", "above", "kPa"),
    "boost_pressure": ("boost_pressure_kpa", "above", "kPa"),
    "speed_error": ("speed_error_rpm", "abs", "rpm"),
}
#: Limits on the dyno's own channels: a trip there cannot rely on the dyno to brake.
DYNO_LIMITS = frozenset({"dyno_current", "dyno_voltage"})
#: Limits that mean nothing in the safe state: the coast-down brings the speed down on purpose
#: (underspeed), and the dyno brakes at its current limit or is off (speed error).  They
#: neither alarm nor trip there, and an alarm of theirs still active clears as the safe state begins.
SAFE_STATE_MOOT = frozenset({"underspeed", "speed_error"})
#: A limit of the ``below`` sense (underspeed) is armed once its channel has reached the warning
#: level, and disarmed in the safe state: a bench restarting from standstill after a reset, or a
#: session that starts below it, is not stalled (a stall monitor arms at speed, as on a real bench).
#: The kernel flag bit of each clamp alarm kind.
CLAMP_FLAGS: dict[str, int] = {"current_clamp": L.FLAG_CURRENT_CLAMP, "voltage_clamp": L.FLAG_VOLTAGE_CLAMP}


@dataclass(frozen=True)
class LimitSpec:
    """One staged limit; ``warning`` is reached before ``trip`` in the limit's sense."""

    name: str
    warning: float
    trip: float
    delay_s: float = 0.0
    reaction: Reaction = "safe_state"

    @property
    def channel(self) -> str:
        """The channel the limit watches."""
        return LIMIT_CHANNELS[self.name][0]

    @property
    def unit(self) -> str:
        """Unit of the watched channel."""
        return LIMIT_CHANNELS[self.name][2]

    def exceeds(self, values: np.ndarray, level: float) -> np.ndarray:
        """Samples beyond ``level`` in this limit's sense (strictly)."""
        sense = LIMIT_CHANNELS[self.name][1]
        if sense == "below":
            return values < level
        if sense == "abs":
            return np.abs(values) > level
        return values > level


@dataclass
class Alarm:
    """One alarm episode as the alarm list shows it."""

    id: int
    time_s: float
    limit: str
    channel: str
    level: AlarmLevel
    value: float
    limit_value: float | None  # none for an emergency stop: no level was crossed
    unit: str
    reaction: str
    cleared_time_s: float | None = None
    acknowledged_by: str | None = None
    acknowledged_time_s: float | None = None  # the session time it was acknowledged at [s]
    acknowledged_at: str | None = None  # the wall clock then (UTC, ISO 8601), where the caller knows it
    by: str | None = None  # who raised it (an emergency stop's operator); none for a limit or a clamp


@dataclass(frozen=True)
class Firing:
    """A limit's trip level held for its delay: where in the block and what to do."""

    index: int
    alarm: Alarm
    reaction: Reaction


def run_lengths(exceeding: np.ndarray, carry: int) -> np.ndarray:
    """Consecutive exceeding samples up to and including each sample (``carry`` before the block)."""
    n = len(exceeding)
    idx = np.arange(1, n + 1)
    last_clear = np.maximum.accumulate(np.where(exceeding, 0, idx)) if n else idx
    runs = idx - last_clear
    return np.where(last_clear == 0, runs + carry, runs)


def delay_samples(delay_s: float, dt_s: float) -> int:
    """Samples a level must be exceeded for before it fires (at least one)."""
    return max(1, math.ceil(delay_s / dt_s - 1e-9))


class LimitMonitor:
    """Evaluates staged limits over blocks of rows and keeps the alarm list."""

    def __init__(self, limits: list[LimitSpec], dt_s: float, *, clamp_min_off_s: float = 0.5) -> None:
        self.dt_s = dt_s
        self.limits: dict[str, LimitSpec] = {lim.name: lim for lim in limits}
        self.alarms: list[Alarm] = []
        self.clamp_min_off_s = clamp_min_off_s
        self._runs: dict[tuple[str, str], int] = {}
        self._active: dict[tuple[str, str], Alarm] = {}
        self._clamp_open: dict[str, Alarm] = {}
        self._clamp_last_on_s: dict[str, float] = {}
        self._armed: set[str] = set()

    def set_limit(self, spec: LimitSpec) -> LimitSpec:
        """Replace (or add) a limit; its delay counters start again."""
        self.limits[spec.name] = spec
        for level in ("warning", "trip"):
            self._runs.pop((spec.name, level), None)
        return spec

    def scan(
        self, rows: np.ndarray, *, engine_speed_control: bool = False, ignore: frozenset[str] = frozenset()
    ) -> tuple[list[Alarm], Firing | None]:
        """Alarms raised in ``rows`` (sample-major), clearances, and the first trip firing, if any.

        The scan ends after the first trip firing whose reaction is not ``warn``: the
        caller re-simulates from there in the safe state and scans those rows next.
        ``engine_speed_control``: the engine holds the speed (T/n) in these rows, so the speed
        error (reference - speed) is watched although the dyno is in torque mode.
        ``ignore``: limits not evaluated in these rows (the safe state's
        :data:`SAFE_STATE_MOOT`); an alarm of theirs still active clears at the first of
        these rows, their delay counters start again afterwards, and an underspeed limit
        arms again only at speed (see :data:`SAFE_STATE_MOOT`).
        """
        if not len(rows):
            return [], None
        t = rows[:, L.O_TIME]
        speed_mode = (rows[:, L.O_MODE] == L.MODE_SPEED) | engine_speed_control
        runs_of: dict[tuple[str, str], np.ndarray] = {}
        fires: list[tuple[int, str, str]] = []
        for spec in self.limits.values():
            if spec.name in ignore:
                for level in ("warning", "trip"):
                    self._runs.pop((spec.name, level), None)
                    moot = self._active.pop((spec.name, level), None)
                    if moot is not None:
                        moot.cleared_time_s = float(t[0])  # the limit stops applying with these rows
                self._armed.discard(spec.name)
                continue
            values = rows[:, L.CHANNEL_INDEX[spec.channel]]
            need = delay_samples(spec.delay_s, self.dt_s)
            armed = np.ones(len(values), dtype=bool)
            if LIMIT_CHANNELS[spec.name][1] == "below" and spec.name not in self._armed:
                reached = np.flatnonzero(~spec.exceeds(values, spec.warning))
                armed[: reached[0] if len(reached) else len(values)] = False
                if len(reached):
                    self._armed.add(spec.name)
            for level, threshold in (("warning", spec.warning), ("trip", spec.trip)):
                exceeding = spec.exceeds(values, threshold) & armed
                if spec.name == "speed_error":
                    exceeding &= speed_mode  # the error of a stale setpoint means nothing where nothing holds the speed
                runs = run_lengths(exceeding, self._runs.get((spec.name, level), 0))
                runs_of[(spec.name, level)] = runs
                fires.extend((int(k), spec.name, level) for k in np.flatnonzero(runs == need))
        fires.sort(key=lambda f: (f[0], f[2] != "warning"))
        stop_at, firing = len(rows), None
        new: list[Alarm] = []
        for index, name, level in fires:
            if index >= stop_at:
                break
            spec = self.limits[name]
            threshold = spec.trip if level == "trip" else spec.warning
            alarm = Alarm(
                len(self.alarms) + len(new) + 1,
                float(t[index]),
                name,
                spec.channel,
                level,  # type: ignore[arg-type]
                float(rows[index, L.CHANNEL_INDEX[spec.channel]]),
                threshold,
                spec.unit,
                spec.reaction if level == "trip" else "warn",
            )
            new.append(alarm)
            if level == "trip" and spec.reaction != "warn" and firing is None:
                firing = Firing(index, alarm, spec.reaction)
                stop_at = index + 1
        by_key: dict[tuple[str, str], list[Alarm]] = {}
        for a in new:
            by_key.setdefault((a.limit, a.level), []).append(a)
        for key, runs in runs_of.items():
            runs = runs[:stop_at]
            clear_idx = np.flatnonzero(runs == 0)
            open_alarms = ([self._active[key]] if key in self._active else []) + by_key.get(key, [])
            self._active.pop(key, None)
            for a in open_alarms:
                later = clear_idx[t[clear_idx] > a.time_s]
                if len(later):
                    a.cleared_time_s = float(t[later[0]])
                else:
                    self._active[key] = a
            self._runs[key] = int(runs[-1])
        self.alarms.extend(new)
        return new, firing

    def add_clamp(self, time_s: float, kind: str, value: float, limit_value: float, unit: str) -> Alarm:
        """A dyno clamp episode in the alarm list; :meth:`track_clamps` clears it.

        ``value`` is the clamped quantity: the current of a current clamp, the voltage the dyno's
        controller demanded (``dyno_voltage_demand_v``, beyond the bus voltage) of a voltage clamp.
        """
        channel = "dyno_current_a" if kind == "current_clamp" else "dyno_voltage_demand_v"
        alarm = Alarm(len(self.alarms) + 1, time_s, kind, channel, "clamp", value, limit_value, unit, "warn")
        self.alarms.append(alarm)
        self._clamp_open[kind] = alarm
        return alarm

    def add_emergency_stop(self, time_s: float, speed_rpm: float, by: str) -> Alarm:
        """An emergency stop in the alarm list: a trip-level row with who pressed it and the speed then.

        It has no limit value, is acknowledged like any alarm, and clears at the reset
        (:meth:`release_emergency_stops`).
        """
        alarm = Alarm(
            len(self.alarms) + 1, time_s, "emergency_stop", "speed_measured_rpm", "trip", speed_rpm, None, "rpm", "e_stop", by=by
        )
        self.alarms.append(alarm)
        return alarm

    def release_emergency_stops(self, time_s: float) -> list[Alarm]:
        """Clear the emergency stops still active at ``time_s`` (the reset); returns them."""
        released = [a for a in self.alarms if a.limit == "emergency_stop" and a.cleared_time_s is None]
        for a in released:
            a.cleared_time_s = time_s
        return released

    def track_clamps(self, rows: np.ndarray) -> list[Alarm]:
        """Give each open clamp episode its clear time once the clamp has ended; returns those cleared now.

        An episode ends as :class:`~engine_core.simulation.FlagEvents` ends it: the flag has
        been off for more than ``clamp_min_off_s`` (a clamp chattering every few periods is one
        episode).  Its clear time is the first sample without the flag after the last one with
        it, so it does not depend on how the rows are chunked.
        """
        if not len(rows):
            return []
        t = rows[:, L.O_TIME]
        flags = rows[:, L.O_FLAGS].astype(np.int64)
        cleared: list[Alarm] = []
        for kind, bit in CLAMP_FLAGS.items():
            on = np.flatnonzero(flags & bit)
            if len(on):
                self._clamp_last_on_s[kind] = float(t[on[-1]])
            alarm = self._clamp_open.get(kind)
            last_on = self._clamp_last_on_s.get(kind)
            if alarm is None or last_on is None or last_on < alarm.time_s:
                continue
            if float(t[-1]) - last_on > self.clamp_min_off_s:
                alarm.cleared_time_s = last_on + self.dt_s
                del self._clamp_open[kind]
                cleared.append(alarm)
        return sorted(cleared, key=lambda a: a.cleared_time_s or 0.0)

    def acknowledge(self, by: str, time_s: float, at: str | None = None) -> list[Alarm]:
        """Acknowledge every unacknowledged alarm at session time ``time_s`` (wall clock ``at``); returns those acknowledged now."""
        done = [a for a in self.alarms if a.acknowledged_by is None]
        for a in done:
            a.acknowledged_by, a.acknowledged_time_s, a.acknowledged_at = by, time_s, at
        return done
