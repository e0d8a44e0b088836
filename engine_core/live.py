"""Interactive bench session: operator commands between chunks of simulated time.

The session itself is not paced; the caller (the server's live runner) advances it in
small chunks at the wall-clock rate it wants.  Commands take effect at the next chunk
and are bumpless (the kernel re-initialises the dyno PI on a mode change and rate-limits
setpoints).  The overspeed trip lives in the kernel, never in the caller.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from engine_core.config import LiveConfig
from engine_core.errors import ConfigError
from engine_core.plant import layout as L
from engine_core.plant.bench import Bench
from engine_core.plant.params import LimitParams, SensorParams
from engine_core.simulation import FlagEvents, load_signal

LiveStatus = Literal["running", "succeeded", "tripped", "failed", "cancelled"]


#: How a live session can end on request (see :meth:`LiveSession.stop`).
StopKind = Literal["operator", "emergency", "cancel", "unattended", "shutdown"]


@dataclass
class LiveCommand:
    """The operator's current demands; ``None`` fields are left unchanged by :meth:`LiveSession.command`."""

    throttle_deg: float
    dyno_mode: str
    setpoint_rpm: float
    load_torque_nm: float


@dataclass
class LiveSession:
    """A bench being operated live.  Create with :meth:`start`."""

    config: LiveConfig
    bench: Bench
    demand: LiveCommand
    status: LiveStatus = "running"
    reason: str = ""
    events: list[dict[str, Any]] = field(default_factory=list)
    _blocks: list[np.ndarray] = field(default_factory=list)
    _flag_events: FlagEvents = field(default_factory=FlagEvents)

    @classmethod
    def start(cls, config: LiveConfig) -> LiveSession:
        """A session in steady state at the config's initial operating point.

        The load profile's value at t = 0 is the starting load; after that the operator
        commands the load.
        """
        load0 = float(load_signal(config.dyno.load, np.zeros(1))[0])
        bench = Bench(
            config.plant.to_params(),
            limits=LimitParams(**config.limits.model_dump()),
            sensors=SensorParams(**config.noise.model_dump()),
            throttle_deg=config.initial.throttle_deg if config.initial.throttle_deg is not None else 5.0,
            speed_rpm=config.initial.speed_rpm,
            mode=config.dyno.mode,
            load_torque_nm=load0,
            setpoint_ramp_rpm_per_s=config.dyno.ramp_rate_rpm_per_s,
            seed=config.seed,
        )
        demand = LiveCommand(bench.operating_point.throttle_deg, config.dyno.mode, config.dyno.setpoint_rpm, load0)
        return cls(config=config, bench=bench, demand=demand)

    @property
    def time_s(self) -> float:
        """Simulated time of the next sample [s]."""
        return self.bench.time_s

    def command(
        self,
        *,
        throttle_deg: float | None = None,
        dyno_mode: str | None = None,
        setpoint_rpm: float | None = None,
        load_torque_nm: float | None = None,
    ) -> LiveCommand:
        """Change the operator's demands; raises :class:`ConfigError` naming a bad field."""
        if self.status != "running":
            raise ConfigError("session", f"the session is {self.status}; commands are not accepted")
        dyno = self.bench.params.dyno
        envelope = dyno.torque_constant_nm_per_a * dyno.current_limit_a
        checks = (
            ("throttle_deg", throttle_deg, 0.0, 90.0),
            ("setpoint_rpm", setpoint_rpm, 0.0, 8000.0),
            ("load_torque_nm", load_torque_nm, -envelope, envelope),
        )
        for name, value, lo, hi in checks:
            if value is not None and not (np.isfinite(value) and lo <= value <= hi):
                raise ConfigError(name, f"{value!r} is outside the allowed range {lo:g} to {hi:g}")
        if dyno_mode is not None and dyno_mode not in L.MODE_NAMES:
            raise ConfigError("dyno_mode", f"{dyno_mode!r} is not one of {sorted(L.MODE_NAMES)}")
        d = self.demand
        self.demand = LiveCommand(
            d.throttle_deg if throttle_deg is None else float(throttle_deg),
            d.dyno_mode if dyno_mode is None else dyno_mode,
            d.setpoint_rpm if setpoint_rpm is None else float(setpoint_rpm),
            d.load_torque_nm if load_torque_nm is None else float(load_torque_nm),
        )
        self.events.append({"time_s": self.time_s, "kind": "command", "message": _describe_change(d, self.demand)})
        return self.demand

    def advance(self, n_steps: int) -> np.ndarray:
        """Simulate ``n_steps`` control periods under the current demand; returns the new rows."""
        if self.status != "running":
            return np.empty((0, L.N_CHANNELS))
        remaining = round(self.config.max_duration_s / self.bench.dt_s) - int(self.bench.state[L.S_STEP])
        n = max(0, min(n_steps, remaining))
        d = self.demand
        block, code = self.bench.advance(
            np.full(n, d.throttle_deg),
            np.full(n, L.MODE_NAMES[d.dyno_mode], dtype=np.int64),
            np.full(n, d.setpoint_rpm),
            np.full(n, d.load_torque_nm),
        )
        rows = block.T
        self._blocks.append(rows)
        if len(rows):
            self.events.extend(self._flag_events.feed(rows[:, L.O_TIME], rows[:, L.O_FLAGS]))
        if code == L.CODE_TRIPPED:
            self.status = "tripped"
            self.reason = f"overspeed trip at {rows[-1, L.O_TIME]:.3f} s: measured {rows[-1, L.O_SPEED_MEAS]:.0f} rpm"
        elif code == L.CODE_NONFINITE:
            self.status, self.reason = "failed", "non-finite simulator state (NaN or inf) detected"
        elif n < n_steps:
            self.status, self.reason = "succeeded", f"reached the session limit of {self.config.max_duration_s:g} s"
        return rows

    def stop(self, how: StopKind = "operator", *, unattended_s: float = 0.0) -> None:
        """End the session.

        ``how``: ``"operator"`` (a normal stop), ``"emergency"`` (throttle closed, fuel cut),
        ``"cancel"`` (ended by a cancel request, e.g. from the run history), ``"unattended"``
        (the watchdog, after ``unattended_s`` wall seconds with no client in control) or
        ``"shutdown"`` (the server is stopping).
        """
        if self.status != "running":
            return
        t = f"{self.time_s:.3f} s"
        if how == "emergency":
            self.bench.state[L.S_FUEL_CUT] = 1.0
        outcomes: dict[StopKind, tuple[LiveStatus, str, str | None]] = {
            "operator": ("succeeded", f"stopped by the operator at {t}", None),
            "emergency": ("cancelled", f"emergency stop by the operator at {t}", "emergency_stop"),
            "cancel": ("cancelled", f"cancelled by request at {t}", "cancelled"),
            "unattended": ("succeeded", f"stopped at {t}: no client held the control lease for {unattended_s:g} s "
                                        "(the operator's connection was lost)", "unattended_stop"),
            "shutdown": ("succeeded", f"stopped at {t}: the server shut down", None),
        }
        status, reason, event = outcomes[how]
        self.status, self.reason = status, reason
        if event is not None:
            self.events.append({"time_s": self.time_s, "kind": event, "message": reason})

    def rows(self) -> np.ndarray:
        """Every sample recorded so far, sample-major ``(n, N_CHANNELS)``.

        The blocks are merged in place, so repeated calls only copy what is new.
        """
        if not self._blocks:
            return np.empty((0, L.N_CHANNELS))
        if len(self._blocks) > 1:
            self._blocks[:] = [np.concatenate(self._blocks)]
        return self._blocks[0]


def _describe_change(old: LiveCommand, new: LiveCommand) -> str:
    """An operator command as the event log shows it, e.g. ``throttle 5 -> 12.5 deg; dyno mode speed -> torque``."""
    parts = [
        f"{label} {a:g} -> {b:g}{unit}" if isinstance(a, float) else f"{label} {a} -> {b}"
        for label, a, b, unit in (
            ("throttle", old.throttle_deg, new.throttle_deg, " deg"),
            ("dyno mode", old.dyno_mode, new.dyno_mode, ""),
            ("speed setpoint", old.setpoint_rpm, new.setpoint_rpm, " rpm"),
            ("load torque", old.load_torque_nm, new.load_torque_nm, " Nm"),
        )
        if a != b
    ]
    return "operator: " + ("; ".join(parts) if parts else "no change")
