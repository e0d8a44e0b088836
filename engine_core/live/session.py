"""Interactive bench session: operator commands between chunks of simulated time.

The session is not paced; the caller (the server's live runner) advances it in chunks at
the wall-clock rate it wants.  Its life is the :class:`~engine_core.live.state.StateMachine`;
its limits are a :class:`~engine_core.live.limits.LimitMonitor` evaluated on every sample.
When a trip fires at sample ``k``, the chunk is re-simulated up to ``k`` and the bench is
in its safe state from sample ``k + 1`` on, whatever the chunking: throttle closed, fuel
cut, and the dyno braking to the safe speed in speed mode (or off, when the dyno itself
tripped or after an emergency stop).  The safe state is simulated and recorded for the
configured coast-down tail, then the bench holds until a reset or the end.

The mode pair is the dyno's mode and the engine's (:data:`~engine_core.config.MODE_PAIRS`):
n/α, T/α and off/α put the throttle where the operator says; n/T and T/n close a loop on the
throttle (:mod:`~engine_core.live.engine_control`), sample by sample.  Every switch is
bumpless: a new controller starts from the present throttle, a new torque or speed
set-point ramps from the present value, and a dyno switched into torque control holds the
torque it absorbs until told otherwise.

Every action that changes what the bench does is appended to :attr:`LiveSession.log` with
the sample index it took effect at, so :func:`replay` reproduces a session bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from engine_core.config import ENGINE_MODES, MODE_PAIRS, LiveConfig, RampRatesConfig, StagedLimitConfig, mode_pair_error
from engine_core.errors import ConfigError
from engine_core.live.envelope import (
    DynoBound,
    dyno_torque_range_nm,
    engine_torque_envelope_nm,
    speed_band_rpm,
    throttle_ceiling_deg,
    throttle_floor_deg,
)
from engine_core.live.limits import DYNO_LIMITS, SAFE_STATE_MOOT, Alarm, LimitMonitor, LimitSpec
from engine_core.live.state import (
    OPERATING,
    CoastDownPendingError,
    IllegalTransitionError,
    InterlockError,
    SessionState,
    StateMachine,
    StateRefusedError,
    Transition,
)
from engine_core.plant import layout as L
from engine_core.plant.bench import Bench, KernelTables
from engine_core.plant.params import LimitParams, SensorParams
from engine_core.simulation import FlagEvents, load_signal
from engine_core.units import RPM_PER_RAD_S as RAD_S_TO_RPM

if TYPE_CHECKING:
    from engine_core.live.engine_control import EngineControl, SpeedHold, TorqueHold

#: How a session ended, as stored in the run history.
EndStatus = Literal["running", "succeeded", "stopped", "e_stopped", "tripped", "unattended", "cancelled", "shutdown", "failed"]
#: How a live session can end on request (see :meth:`LiveSession.stop`).
StopKind = Literal["operator", "emergency", "cancel", "unattended", "shutdown"]
#: Kept for callers that name the old type.
LiveStatus = EndStatus

#: Share of the dyno's current (the lower of its clamp and its ``dyno_current`` trip) and of its
#: armature voltage (the lower of the bus and the ``dyno_voltage`` trip) that a held demand (a
#: throttle in n/α, a load or engine torque set-point) may load it with in steady state; the rest
#: is the loops' ripple and overshoot.
THROTTLE_CURRENT_SHARE = 0.98


def _shown(rng: tuple[float, float]) -> tuple[float, float]:
    """A range as the console shows it: an empty one (nothing holds there) as its lower end alone."""
    return rng[0], max(rng)


_STOP_STATUS: dict[str, EndStatus] = {
    "operator": "stopped",
    "cancel": "cancelled",
    "unattended": "unattended",
    "shutdown": "shutdown",
}


@dataclass
class LiveCommand:
    """The operator's current demands.

    ``setpoint_rpm`` is the dyno's speed set-point in n/α and n/T, the engine's in T/n;
    ``engine_torque_nm`` is the engine's torque set-point in n/T.
    """

    throttle_deg: float
    dyno_mode: str
    setpoint_rpm: float
    load_torque_nm: float
    engine_mode: str = "throttle"
    engine_torque_nm: float = 0.0

    @property
    def mode_pair(self) -> str:
        """The pair's name (``n/α``, ``T/α``, ``off/α``, ``n/T``, ``T/n``)."""
        return MODE_PAIRS[(self.dyno_mode, self.engine_mode)]


@dataclass(frozen=True)
class UnloadInterlock:
    """When a command that unloads the dyno needs an explicit confirmation.

    Unloading (the dyno switched off, or into torque control at a load of at most
    ``torque_nm``) while the dyno absorbs more than ``torque_nm`` or the shaft turns
    faster than ``speed_rpm`` lets the engine run away with nothing to hold it: refused
    unless the command carries ``confirm``.
    """

    torque_nm: float = 10.0
    speed_rpm: float = 3000.0


@dataclass(frozen=True)
class _Ramp:
    """A set-point ramp anchored at the sample it started at, so it is chunk-invariant."""

    start_value: float
    target: float
    start_step: int
    step_per_sample: float  # 0 = jump

    def values(self, first_step: int, n: int) -> np.ndarray:
        if self.step_per_sample <= 0.0 or self.start_value == self.target:
            return np.full(n, self.target)
        k = np.arange(first_step, first_step + n) - self.start_step + 1
        span = abs(self.target - self.start_value)
        moved = np.minimum(k * self.step_per_sample, span)
        return self.start_value + math.copysign(1.0, self.target - self.start_value) * moved

    def at(self, step: int) -> float:
        return float(self.values(step, 1)[0])


@dataclass
class LiveSession:
    """A bench being operated live.  Create with :meth:`start`."""

    config: LiveConfig
    bench: Bench
    demand: LiveCommand
    monitor: LimitMonitor
    machine: StateMachine = field(default_factory=StateMachine)
    status: EndStatus = "running"
    reason: str = ""
    events: list[dict[str, Any]] = field(default_factory=list)
    log: list[dict[str, Any]] = field(default_factory=list)
    ramps: RampRatesConfig = field(default_factory=RampRatesConfig)
    safe_cause: str = ""  # "tripped" or "e_stopped" while safe
    safe_detail: str = ""
    safe_dyno_off: bool = False
    _safe_coasting: bool = False  # in the safe state above the dyno's braking limit: off until below it
    _safe_until_step: int = 0
    _blocks: list[np.ndarray] = field(default_factory=list)
    _flag_events: FlagEvents = field(default_factory=FlagEvents)
    _throttle: _Ramp = field(default_factory=lambda: _Ramp(0.0, 0.0, 0, 0.0))
    _load: _Ramp = field(default_factory=lambda: _Ramp(0.0, 0.0, 0, 0.0))
    _tables: dict[str, KernelTables] = field(default_factory=dict)
    engine_control: EngineControl | None = None
    _reference: _Ramp = field(default_factory=lambda: _Ramp(0.0, 0.0, 0, 0.0))  # the engine controller's set-point
    _controller: TorqueHold | SpeedHold | None = None
    interlock: UnloadInterlock = field(default_factory=UnloadInterlock)

    @classmethod
    def start(cls, config: LiveConfig, *, by: str = "operator") -> LiveSession:
        """A running session in steady state at the config's initial operating point and dyno mode.

        The mode is the config's ``dyno.mode`` (speed control unless the start request names
        another); nothing is inherited from an earlier session.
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
        op = bench.operating_point
        engine_mode = config.engine_control.mode if config.engine_control is not None else "throttle"
        setpoint = op.speed_rpm if engine_mode == "speed" else config.dyno.setpoint_rpm
        demand = LiveCommand(op.throttle_deg, config.dyno.mode, setpoint, load0, engine_mode, op.engine_torque_nm)
        session = cls(
            config=config,
            bench=bench,
            demand=demand,
            monitor=LimitMonitor(_limit_specs(config), bench.dt_s),
            ramps=config.ramps or RampRatesConfig(speed_rpm_per_s=config.dyno.ramp_rate_rpm_per_s),
            engine_control=_design_engine_control(config),
        )
        session._throttle = _Ramp(demand.throttle_deg, demand.throttle_deg, 0, 0.0)
        session._load = _Ramp(load0, load0, 0, 0.0)
        session._install_tables()
        if session.engine_control is not None:
            session.allowed_ranges()  # computes the envelope at the start speed now, not in the first state request
        if engine_mode != "throttle":
            session._switch_engine(op.throttle_deg, op.speed_rpm, op.engine_torque_nm, load0)
        mode_text = {
            "speed": f"dyno speed control at {config.dyno.setpoint_rpm:g} rpm",
            "torque": f"dyno torque control at {load0:g} Nm",
            "off": "dyno off",
        }[config.dyno.mode]
        engine_text = {
            "throttle": f"throttle {demand.throttle_deg:g} deg",
            "torque": f"engine torque control at {op.engine_torque_nm:.1f} Nm",
            "speed": f"engine speed control at {op.speed_rpm:g} rpm",
        }[engine_mode]
        session._go("running", f"started in {mode_text}, {engine_text} ({demand.mode_pair})", by)
        if session.engine_control is not None:
            session.events.append({"time_s": 0.0, "kind": "engine_control", "message": session.engine_control.describe()})
        return session

    # --- state ------------------------------------------------------------------------
    @property
    def state(self) -> SessionState:
        """The state machine's present state."""
        return self.machine.state

    @property
    def time_s(self) -> float:
        """Simulated time of the next sample [s]."""
        return self.bench.time_s

    @property
    def step(self) -> int:
        """Samples simulated so far."""
        return int(self.bench.state[L.S_STEP])

    @property
    def alarms(self) -> list[Alarm]:
        """Every alarm episode so far."""
        return self.monitor.alarms

    @property
    def transitions(self) -> list[Transition]:
        """Every state change so far."""
        return self.machine.history

    @property
    def tail_done(self) -> bool:
        """In the safe state with the coast-down tail recorded: the bench holds."""
        return self.state == "safe" and self.step >= self._safe_until_step

    @property
    def tail_remaining_s(self) -> float:
        """Coast-down still to record before a reset is accepted [s] (0 outside the safe state)."""
        if self.state != "safe":
            return 0.0
        return max(0, self._safe_until_step - self.step) * self.bench.dt_s

    def unload_condition(self, dyno_mode: str | None, load_torque_nm: float | None) -> str | None:
        """Why a command with this dyno mode and load would unload the dyno under load, or ``None``.

        See :class:`UnloadInterlock`; the present speed and absorbed torque are the last sample's.
        """
        d = self.demand
        new_dyno = d.dyno_mode if dyno_mode is None else dyno_mode
        if new_dyno == d.dyno_mode or new_dyno == "speed":
            return None
        last = self.rows()[-1] if self.rows().size else None
        speed = float(last[L.O_SPEED_MEAS]) if last is not None else self.bench.operating_point.speed_rpm
        absorbed = float(last[L.O_T_DYNO]) if last is not None else d.load_torque_nm
        lim = self.interlock
        if new_dyno == "torque":
            if load_torque_nm is None or abs(load_torque_nm) > lim.torque_nm:
                return None  # bumpless (the dyno holds what it absorbs), or still loaded
            what = f"dyno torque control at {load_torque_nm:g} Nm drops the load"
        else:
            what = "dyno off unloads the engine"
        if abs(absorbed) <= lim.torque_nm and speed <= lim.speed_rpm:
            return None
        return (
            f"{what} at {speed:.0f} rpm with {absorbed:.1f} Nm absorbed "
            f"(the unload interlock holds above {lim.torque_nm:g} Nm or {lim.speed_rpm:g} rpm)"
        )

    def _go(self, to: SessionState, reason: str, by: str, action: str = "") -> Transition:
        t = self.machine.go(to, time_s=self.time_s, reason=reason, by=by, action=action)
        self.events.append(
            {
                "time_s": t.time_s,
                "kind": "state",
                "from": t.from_state,
                "to": t.to_state,
                "by": by,
                "message": f"{t.from_state} -> {t.to_state}: {reason} ({by})",
            }
        )
        return t

    def _record(self, action: str, by: str, **args: Any) -> None:
        self.log.append({"step": self.step, "action": action, "by": by, "args": args})

    # --- operator actions --------------------------------------------------------------
    def envelope_nm(self) -> float:
        """Largest load torque the dyno can hold [Nm] (Kt x current limit)."""
        dyno = self.bench.params.dyno
        return float(dyno.torque_constant_nm_per_a * dyno.current_limit_a)

    def allowed_ranges(self) -> dict[str, tuple[float, float]]:
        """Each numeric command's allowed range at the present operating point.

        The load torque is bounded by the dyno's envelope at the present speed
        (:func:`~engine_core.live.envelope.dyno_torque_range_nm` with its current at
        :data:`THROTTLE_CURRENT_SHARE` of :meth:`dyno_current_bound_a`).  The throttle as
        :meth:`throttle_range` says; the speed set-point by the overspeed trip and, in n/α, by
        :meth:`setpoint_band_rpm` for the held throttle; the engine torque set-point (with
        engine control) by the engine's steady-state envelope there and by the dyno's load
        envelope (in n/T the dyno holds the speed, so it must absorb the engine's torque).
        """
        speed_rpm = abs(float(self.bench.state[L.S_SPEED_RAD_S])) * RAD_S_TO_RPM
        # not the clamp itself: 94.5 Nm (the 450 A clamp) was offered and sat above the 449 A trip
        load = dyno_torque_range_nm(self.bench.params.dyno, speed_rpm, self.dyno_bound())
        out = {
            "throttle_deg": _shown(self.throttle_range(self.demand.dyno_mode, speed_rpm)),
            "setpoint_rpm": self.setpoint_band_rpm(self.demand.dyno_mode, self.demand.engine_mode, self._throttle.target),
            "load_torque_nm": (min(load), load[1]),  # above 4135 rpm nothing but the most is steady
        }
        if self.engine_control is not None:
            # the torque set-point of n/T: the engine's envelope, and what the dyno holding the speed can
            # absorb (brake) or supply (motor) there; 150 Nm at 2000 rpm was accepted, then tripped the
            # dyno's current limit within 2 s
            lo, hi = engine_torque_envelope_nm(self.bench.params, speed_rpm)
            out["engine_torque_nm"] = (max(lo, load[0]), max(max(lo, load[0]), min(hi, load[1])))
        return out

    def dyno_current_bound_a(self) -> float:
        """The dyno current a held demand must stay under [A]: the lower of the clamp and the ``dyno_current`` trip."""
        current_a = self.bench.params.dyno.current_limit_a
        spec = self.monitor.limits.get("dyno_current")
        if spec is not None and spec.reaction != "warn":
            current_a = min(current_a, spec.trip)
        return current_a

    def dyno_bound(self) -> DynoBound:
        """What a held demand may load the dyno with: :data:`THROTTLE_CURRENT_SHARE` of its current and voltage bounds.

        The current's is :meth:`dyno_current_bound_a`; the voltage's the lower of the bus and the
        ``dyno_voltage`` trip (95.9 V by default: offered up to the 96 V bus, 3850 rpm at 9 deg held
        its armature at the bus and tripped it).
        """
        voltage_v = self.bench.params.dyno.bus_voltage_v
        spec = self.monitor.limits.get("dyno_voltage")
        if spec is not None and spec.reaction != "warn":
            voltage_v = min(voltage_v, spec.trip)
        return DynoBound(THROTTLE_CURRENT_SHARE * self.dyno_current_bound_a(), THROTTLE_CURRENT_SHARE * voltage_v)

    def throttle_range(self, dyno_mode: str, speed_rpm: float) -> tuple[float, float]:
        """The throttle's allowed range [deg] with the dyno in ``dyno_mode`` at ``speed_rpm`` (empty, ``hi < lo``, where nothing holds).

        The plate's travel from closed to wide open (the kernel clamps its command there:
        90 deg less the closed angle).  With the dyno holding the speed (n/α) also no more
        than it absorbs there in steady state, and no less than it can make up by motoring,
        with its current at :data:`THROTTLE_CURRENT_SHARE` of the lower of its clamp and the
        ``dyno_current`` trip (:func:`~engine_core.live.envelope.throttle_ceiling_deg`,
        :func:`~engine_core.live.envelope.throttle_floor_deg`): 8 deg at 1000 rpm was
        accepted, held the dyno at its 450 A clamp and tripped it; a closed throttle at
        4000 rpm was accepted, and the dyno, whose back-emf there is above its bus voltage
        and so brakes at least 51 Nm, could not hold the speed.
        """
        max_deg = float(self.bench.tables.constants[L.C_THR_MAX_DEG])
        if dyno_mode != "speed":
            return 0.0, max_deg
        least_nm, absorb_nm = dyno_torque_range_nm(self.bench.params.dyno, speed_rpm, self.dyno_bound())
        lo = throttle_floor_deg(self.bench.params, speed_rpm, least_nm, max_deg)
        return lo, throttle_ceiling_deg(self.bench.params, speed_rpm, absorb_nm, max_deg)

    def setpoint_band_rpm(self, dyno_mode: str, engine_mode: str, throttle_deg: float) -> tuple[float, float]:
        """The speed set-point's allowed range [rpm]: below the overspeed trip and, in n/α, where the dyno holds ``throttle_deg``.

        See :func:`~engine_core.live.envelope.speed_band_rpm`: a dyno holding a speed must
        absorb or supply the held throttle's steady-state torque there.
        """
        hi = self._setpoint_max_rpm()
        if dyno_mode != "speed" or engine_mode != "throttle":
            return 0.0, hi
        return speed_band_rpm(self.bench.params, throttle_deg, self.dyno_bound(), hi)

    def braking_limit_rpm(self) -> float:
        """Highest speed [rpm] at which the dyno can brake within its current clamp.

        Above it the back-emf less the bus voltage drives more than the clamp through the armature
        (``(Ke w - Vbus) / R > I_max``, the converter cannot hold it back): braking from 6000 rpm drew
        3 kA, 640 Nm.  The safe state coasts with the dyno off down to it.
        """
        d = self.bench.params.dyno
        return (d.bus_voltage_v + d.armature_resistance_ohm * d.current_limit_a) / d.back_emf_constant_v_per_rad_s * RAD_S_TO_RPM

    def _holdable_max_rpm(self) -> float:
        """Highest speed [rpm] at which the dyno can hold any throttle steady (its minimum brake reaches its current bound)."""
        d, bound = self.bench.params.dyno, self.dyno_bound()
        return (bound.voltage_v + d.armature_resistance_ohm * bound.current_a) / d.back_emf_constant_v_per_rad_s * RAD_S_TO_RPM

    def _setpoint_max_rpm(self) -> float:
        """The speed set-point's ceiling [rpm]: the overspeed trip, at most 8000 rpm."""
        trip = self.monitor.limits["overspeed"].trip if "overspeed" in self.monitor.limits else 8000.0
        return float(min(8000.0, trip))

    def command(
        self,
        *,
        throttle_deg: float | None = None,
        dyno_mode: str | None = None,
        setpoint_rpm: float | None = None,
        load_torque_nm: float | None = None,
        engine_mode: str | None = None,
        engine_torque_nm: float | None = None,
        confirm: bool = False,
        by: str = "operator",
    ) -> LiveCommand:
        """Change the operator's demands.

        Raises :class:`ConfigError` naming a bad field, :class:`StateRefusedError` when the
        session takes no commands (safe state, ended), or :class:`InterlockError` when the
        command would unload the dyno under load (:meth:`unload_condition`) without ``confirm``.
        """
        if self.state not in OPERATING:
            raise StateRefusedError(self.state, "commands")
        if dyno_mode is not None and dyno_mode not in L.MODE_NAMES:
            raise ConfigError("dyno_mode", f"{dyno_mode!r} is not one of {sorted(L.MODE_NAMES)}")
        if engine_mode is not None and engine_mode not in ENGINE_MODES:
            raise ConfigError("engine_mode", f"{engine_mode!r} is not one of {list(ENGINE_MODES)}")
        new_dyno = self.demand.dyno_mode if dyno_mode is None else dyno_mode
        new_engine = self.demand.engine_mode if engine_mode is None else engine_mode
        problem = mode_pair_error(new_dyno, new_engine)
        if problem is not None:
            raise ConfigError("engine_mode" if engine_mode is not None else "dyno_mode", problem)
        if new_engine != "throttle" and self.engine_control is None:
            raise ConfigError(
                "engine_mode",
                f"engine {new_engine} control needs engine_control in the start document (the controllers are designed at the start)",
            )
        if throttle_deg is not None and new_engine != "throttle":
            raise ConfigError(
                "throttle_deg", f"the throttle is held by the engine's {new_engine} control; switch engine_mode to throttle"
            )
        if engine_torque_nm is not None and new_engine != "torque":
            raise ConfigError("engine_torque_nm", "is the set-point of engine torque control (n/T); switch engine_mode to torque")
        ranges = self.allowed_ranges()
        # the throttle is held at the speed this command leaves the dyno at (the passage there is a transient)
        speed_rpm = float(self.bench.state[L.S_SPEED_RAD_S]) * RAD_S_TO_RPM
        max_rpm = self._setpoint_max_rpm()
        if setpoint_rpm is not None and new_dyno == "speed" and 0.0 <= setpoint_rpm <= max_rpm:
            speed_rpm = float(setpoint_rpm)
        held_deg = self._throttle.target
        if throttle_deg is not None:  # the throttle is checked at the new speed, the speed only against the trip
            ranges["throttle_deg"] = self.throttle_range(new_dyno, speed_rpm)
            ranges["setpoint_rpm"] = (0.0, max_rpm)
        elif setpoint_rpm is not None:  # the held throttle must fit at the new speed
            ranges["setpoint_rpm"] = self.setpoint_band_rpm(new_dyno, new_engine, held_deg)
        for name, value in (
            ("throttle_deg", throttle_deg),
            ("setpoint_rpm", setpoint_rpm),
            ("load_torque_nm", load_torque_nm),
            ("engine_torque_nm", engine_torque_nm),
        ):
            if value is None:
                continue
            lo, hi = ranges[name]
            if not (np.isfinite(value) and lo <= value <= hi):
                where = ""
                if name in ("load_torque_nm", "engine_torque_nm"):
                    where = f" at {self.bench.state[L.S_SPEED_RAD_S] * RAD_S_TO_RPM:.0f} rpm"
                elif name == "throttle_deg" and new_dyno == "speed" and hi < lo:
                    raise ConfigError(
                        name,
                        f"no throttle lets the dyno hold {speed_rpm:.0f} rpm steady: there its back-emf brakes with more "
                        f"than the current it may carry; set a lower speed (below about {self._holdable_max_rpm():.0f} rpm)",
                    )
                elif name == "throttle_deg" and new_dyno == "speed":
                    where = f" at {speed_rpm:.0f} rpm (the torque the dyno holding that speed can absorb or supply)"
                elif name == "setpoint_rpm" and lo == hi == max_rpm:
                    where = f": no speed set-point lets the dyno hold the throttle at {held_deg:.2f} deg steady; move the throttle first"
                elif name == "setpoint_rpm" and 0.0 <= value <= max_rpm:
                    where = (
                        f" with the throttle held at {held_deg:.2f} deg (the torque the dyno holding that speed can absorb"
                        " or supply); move the throttle first, or in the same command"
                    )
                elif name == "setpoint_rpm":
                    where = " (below the overspeed trip)"
                digits = 2 if name == "throttle_deg" else 1  # the throttle's bounds are rounded to 0.01 deg
                raise ConfigError(name, f"{value!r} is outside the allowed range {lo:.{digits}f} to {hi:.{digits}f}{where}")
        unload = self.unload_condition(dyno_mode, load_torque_nm)
        if unload is not None and not confirm:
            raise InterlockError(unload)
        if unload is not None:
            self.events.append(
                {"time_s": self.time_s, "kind": "interlock_override", "by": by, "message": f"{by} confirmed: {unload}"}
            )
        args: dict[str, Any] = {
            k: v
            for k, v in (
                ("throttle_deg", throttle_deg),
                ("dyno_mode", dyno_mode),
                ("setpoint_rpm", setpoint_rpm),
                ("load_torque_nm", load_torque_nm),
                ("engine_mode", engine_mode),
                ("engine_torque_nm", engine_torque_nm),
            )
            if v is not None
        }
        self._record("command", by, **args)
        return self._apply_command(by=by, **args)

    def _apply_command(
        self,
        *,
        by: str,
        throttle_deg: float | None = None,
        dyno_mode: str | None = None,
        setpoint_rpm: float | None = None,
        load_torque_nm: float | None = None,
        engine_mode: str | None = None,
        engine_torque_nm: float | None = None,
    ) -> LiveCommand:
        d = self.demand
        step = self.step
        last = self.rows()[-1] if self.rows().size else None
        # the present operating point: what a switch starts from
        thr_now = float(last[L.O_THR_CMD]) if last is not None else self._throttle.target
        speed_now = float(last[L.O_SPEED_MEAS]) if last is not None else self.bench.operating_point.speed_rpm
        torque_now = float(last[L.O_TORQUE]) if last is not None else self.bench.operating_point.engine_torque_nm
        absorbed_now = float(last[L.O_T_DYNO]) if last is not None else self._load.target
        new_engine = d.engine_mode if engine_mode is None else engine_mode
        new_dyno = d.dyno_mode if dyno_mode is None else dyno_mode
        engine_switch = new_engine != d.engine_mode
        to_torque = new_dyno == "torque" and d.dyno_mode != "torque"
        load = d.load_torque_nm if load_torque_nm is None else float(load_torque_nm)
        if to_torque and load_torque_nm is None:
            load = absorbed_now  # the dyno holds the torque it absorbs now
        throttle = d.throttle_deg if throttle_deg is None else float(throttle_deg)
        if engine_switch and new_engine == "throttle" and throttle_deg is None:
            throttle = thr_now  # the throttle stays where the controller left it
        torque_sp = d.engine_torque_nm if engine_torque_nm is None else float(engine_torque_nm)
        if engine_switch and new_engine == "torque" and engine_torque_nm is None:
            torque_sp = torque_now
        speed_sp = d.setpoint_rpm if setpoint_rpm is None else float(setpoint_rpm)
        self.demand = LiveCommand(throttle, new_dyno, speed_sp, load, new_engine, torque_sp)
        dt = self.bench.dt_s
        if throttle_deg is not None or (engine_switch and new_engine == "throttle"):
            start = thr_now if engine_switch else (self._throttle.at(step - 1) if step else self._throttle.target)
            self._throttle = _Ramp(start, throttle, step, self.ramps.throttle_deg_per_s * dt)
        if load_torque_nm is not None or to_torque:
            start = absorbed_now if to_torque else (self._load.at(step - 1) if step else self._load.target)
            self._load = _Ramp(start, load, step, self.ramps.torque_nm_per_s * dt)
        if engine_switch and new_engine != "throttle":
            self._switch_engine(thr_now, speed_now, torque_now, absorbed_now if new_dyno == "torque" else load)
        elif new_engine == "torque" and engine_torque_nm is not None:
            self._reference = self._ramp_from(self._reference, torque_sp, self.ramps.torque_nm_per_s)
        elif new_engine == "speed" and setpoint_rpm is not None:
            self._reference = self._ramp_from(self._reference, speed_sp, self.ramps.speed_rpm_per_s)
        if new_engine == "throttle":
            self._controller = None
        self.events.append(
            {"time_s": self.time_s, "kind": "command", "by": by, "message": f"{by}: " + _describe_change(d, self.demand)}
        )
        if engine_switch or new_dyno != d.dyno_mode:
            self.events.append(
                {
                    "time_s": self.time_s,
                    "kind": "mode",
                    "by": by,
                    "message": f"{by}: mode {d.mode_pair} -> {self.demand.mode_pair} at throttle {thr_now:.2f} deg, "
                    f"{speed_now:.0f} rpm, engine torque {torque_now:.1f} Nm",
                }
            )
        return self.demand

    def _ramp_from(self, ramp: _Ramp, target: float, rate_per_s: float) -> _Ramp:
        """A set-point ramp from where ``ramp`` is now to ``target``."""
        step = self.step
        return _Ramp(ramp.at(step - 1) if step else ramp.target, target, step, rate_per_s * self.bench.dt_s)

    def _switch_engine(self, throttle_deg: float, speed_rpm: float, torque_nm: float, load_nm: float) -> None:
        """A fresh engine controller for the demand's engine mode, from the present throttle and operating point."""
        ec, d, step, dt = self.engine_control, self.demand, self.step, self.bench.dt_s
        assert ec is not None
        if d.engine_mode == "torque":
            self._controller = ec.torque_hold(throttle_deg)
            self._reference = _Ramp(torque_nm, d.engine_torque_nm, step, self.ramps.torque_nm_per_s * dt)
        else:
            self._controller = ec.speed_hold(throttle_deg, speed_rpm, load_nm)
            self._reference = _Ramp(speed_rpm, d.setpoint_rpm, step, self.ramps.speed_rpm_per_s * dt)

    def set_ramps(self, ramps: RampRatesConfig, *, by: str = "operator") -> RampRatesConfig:
        """Change the set-point ramp rates (live); logged."""
        self._record("ramps", by, **ramps.model_dump())
        return self._apply_ramps(ramps, by)

    def _apply_ramps(self, ramps: RampRatesConfig, by: str) -> RampRatesConfig:
        old = self.ramps
        self.ramps = ramps
        self._install_tables()
        self.events.append(
            {
                "time_s": self.time_s,
                "kind": "ramps",
                "by": by,
                "message": f"{by}: ramps speed {old.speed_rpm_per_s:g} -> {ramps.speed_rpm_per_s:g} rpm/s, torque "
                f"{old.torque_nm_per_s:g} -> {ramps.torque_nm_per_s:g} Nm/s, throttle "
                f"{old.throttle_deg_per_s:g} -> {ramps.throttle_deg_per_s:g} deg/s",
            }
        )
        return ramps

    def set_limit(self, limit: StagedLimitConfig, *, by: str = "operator") -> LimitSpec:
        """Replace one staged limit while running; the change is an event."""
        if self.state == "ended":
            raise ConfigError("session", "the session has ended; limits cannot change")
        self._record("limit", by, **limit.model_dump())
        return self._apply_limit(limit, by)

    def _apply_limit(self, limit: StagedLimitConfig, by: str) -> LimitSpec:
        old = self.monitor.limits.get(limit.name)
        spec = self.monitor.set_limit(LimitSpec(limit.name, limit.warning, limit.trip, limit.delay_s, limit.reaction))
        before = f"{old.warning:g}/{old.trip:g} {old.unit}, {old.delay_s:g} s, {old.reaction}" if old else "none"
        self.events.append(
            {
                "time_s": self.time_s,
                "kind": "limit_change",
                "by": by,
                "message": f"{by}: limit {limit.name} {before} -> {spec.warning:g}/{spec.trip:g} {spec.unit}, "
                f"{spec.delay_s:g} s, {spec.reaction}",
            }
        )
        return spec

    def pause(self, *, by: str = "operator") -> None:
        """Hold the present demand (a sequence stops counting its dwell)."""
        self._require("running", "paused", "pause")
        self._record("pause", by)
        self._go("paused", "paused", by, "pause")

    def resume(self, *, by: str = "operator") -> None:
        """From ``paused`` back to ``running``."""
        self._require("paused", "running", "resume")
        self._record("resume", by)
        self._go("running", "resumed", by, "resume")

    def _require(self, state: SessionState, to: SessionState, action: str) -> None:
        if self.state != state:
            raise IllegalTransitionError(self.state, to, action)

    def emergency_stop(self, *, by: str = "operator") -> None:
        """Emergency stop: throttle closed, fuel cut, dyno off; the coast-down is recorded."""
        if not self.machine.can("e_stopped"):
            raise IllegalTransitionError(self.state, "e_stopped", "emergency stop")
        self._record("estop", by)
        self._enter_safe("e_stopped", f"emergency stop by {by}", by, dyno_off=True)

    def reset(self, *, by: str = "operator", acknowledge: bool = False, at: str | None = None) -> None:
        """From the safe state back to running, once the coast-down is recorded and the alarms acknowledged (at wall clock ``at``).

        The bench resumes bumplessly from the safe state: dyno speed control at the
        present safe setpoint, throttle closed; fuel is restored.  Raises
        :class:`CoastDownPendingError` (naming the seconds left) before the tail is recorded.
        """
        self._require("safe", "running", "reset")
        if not acknowledge:
            raise ConfigError(
                "acknowledge",
                "a reset needs acknowledge = true, the operator's confirmation that the alarms were seen "
                "(an acknowledgement sent before does not stand for it)",
            )
        if not self.tail_done:
            raise CoastDownPendingError(self.tail_remaining_s, self.config.safe_state.tail_s)
        self._record("reset", by)
        self._apply_reset(by, at=at)

    def _apply_reset(self, by: str, at: str | None = None) -> None:
        self.monitor.acknowledge(by, self.time_s, at)
        self.monitor.release_emergency_stops(self.time_s)
        # bumpless: the dyno holds the speed the shaft has now (during the coast-down that is above
        # the safe speed, which the dyno would otherwise brake to at its current limit)
        speed_rad_s = max(0.0, float(self.bench.state[L.S_SPEED_RAD_S]))
        self.bench.state[L.S_SETPOINT_RAD_S] = speed_rad_s
        speed_rpm = speed_rad_s * RAD_S_TO_RPM
        self.demand = LiveCommand(0.0, "speed", speed_rpm, 0.0)
        step = self.step
        self._throttle = _Ramp(0.0, 0.0, step, 0.0)
        self._load = _Ramp(0.0, 0.0, step, 0.0)
        self._controller = None
        cause = self.safe_cause
        self._go(
            "running",
            f"reset after {cause}, alarms acknowledged; dyno speed control at {speed_rpm:.0f} rpm, throttle 0 deg",
            by,
            "reset",
        )
        self.safe_cause, self.safe_detail, self.safe_dyno_off, self._safe_coasting = "", "", False, False
        self._install_tables()

    def acknowledge(self, *, by: str = "operator", at: str | None = None) -> list[Alarm]:
        """Acknowledge every open alarm: who, the session time and the wall clock ``at`` (if given) go into the alarm list."""
        done = self.monitor.acknowledge(by, self.time_s, at)
        if done:
            self.events.append(
                {"time_s": self.time_s, "kind": "acknowledge", "by": by, "message": f"{by} acknowledged {len(done)} alarm(s)"}
            )
        return done

    def stop(self, how: StopKind = "operator", *, by: str = "operator", unattended_s: float = 0.0) -> None:
        """End the session (``"emergency"`` goes to the safe state first, as :meth:`emergency_stop`).

        The stored status is how it ended: ``stopped`` (operator), ``cancelled``,
        ``unattended`` (the watchdog, after ``unattended_s`` wall seconds without a
        lease holder), ``shutdown``; a session ended from the safe state keeps the cause
        of that state (``tripped`` or ``e_stopped``).
        """
        if self.state == "ended":
            return
        if how == "emergency":
            if self.state in OPERATING:
                self.emergency_stop(by=by)
            return
        t = f"{self.time_s:.3f} s"
        reasons = {
            "operator": f"stopped by {by} at {t}",
            "cancel": f"cancelled by request at {t}",
            "unattended": f"stopped at {t}: no client held the control lease for {unattended_s:g} s (the operator's connection was lost)",
            "shutdown": f"stopped at {t}: the server shut down",
        }
        reason = reasons[how]
        if self.state in ("safe", "tripped", "e_stopped") and self.safe_cause:
            self.status = "tripped" if self.safe_cause == "tripped" else "e_stopped"
            self.reason = f"{self.safe_detail}; then {reason}"
        else:
            self.status, self.reason = _STOP_STATUS[how], reason
        self._go(
            "ended", reason, by if how == "operator" else {"unattended": "watchdog", "shutdown": "server", "cancel": by}[how]
        )
        if how in ("unattended", "cancel"):
            self.events.append(
                {"time_s": self.time_s, "kind": "unattended_stop" if how == "unattended" else "cancelled", "message": reason}
            )

    def complete(self, reason: str, *, by: str = "sequence") -> None:
        """End as ``succeeded``: what the session was for (a sequence) is done."""
        if self.state in OPERATING:
            self.status, self.reason = "succeeded", reason
            self._go("ended", reason, by)

    def fail(self, reason: str) -> None:
        """End as ``failed`` (the simulator or the runner broke)."""
        if self.state != "ended":
            self._go("ended", reason, "server")
        self.status, self.reason = "failed", reason

    # --- simulation --------------------------------------------------------------------
    def advance(self, n_steps: int) -> np.ndarray:
        """Simulate up to ``n_steps`` control periods; returns the new rows (sample-major).

        Nothing is simulated once ended, or in the safe state after the tail.
        """
        out: list[np.ndarray] = []
        remaining = n_steps
        while remaining > 0 and self.state != "ended":
            limit_steps = round(self.config.max_duration_s / self.bench.dt_s) - self.step
            if self.state == "safe":
                limit_steps = min(limit_steps, self._safe_until_step - self.step)
                if limit_steps <= 0 and self.step >= self._safe_until_step:
                    break
            n = max(0, min(remaining, limit_steps))
            if n == 0:
                if self.state in OPERATING:
                    self.status, self.reason = "succeeded", f"reached the session limit of {self.config.max_duration_s:g} s"
                    self._go("ended", self.reason, "server")
                break
            rows = self._run_block(n)
            out.append(rows)
            remaining -= len(rows)
            if not len(rows):
                break
        return np.concatenate(out) if out else np.empty((0, L.N_CHANNELS))

    def _inputs(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        step = self.step
        if self.state in ("safe", "tripped", "e_stopped"):
            mode = L.MODE_OFF if self.safe_dyno_off or self._safe_coasting else L.MODE_SPEED
            return (np.zeros(n), np.full(n, mode, dtype=np.int64), np.full(n, self.config.safe_state.safe_speed_rpm), np.zeros(n))
        d = self.demand
        return (
            self._throttle.values(step, n),
            np.full(n, L.MODE_NAMES[d.dyno_mode], dtype=np.int64),
            self._reference.values(step, n) if d.engine_mode == "speed" else np.full(n, d.setpoint_rpm),
            self._load.values(step, n),
        )

    def _closed_loop(self, inputs: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]) -> tuple[np.ndarray, int]:
        """Run the block with the engine controller on the throttle, one period at a time.

        The controller's commands are written into ``inputs[0]``, so the block can be
        re-simulated open loop (a trip's re-simulation gives the same samples).
        """
        controller = self._controller
        assert controller is not None
        throttle, mode, setpoint, load = inputs
        n = len(throttle)
        reference = self._reference.values(self.step, n)
        out = np.empty((L.N_CHANNELS, n))
        speed_noise, flange_noise = self.bench.draw_noise(n)
        rows = self.rows()
        previous = rows[-1] if rows.size else np.full(L.N_CHANNELS, np.nan)
        done, code = 0, L.CODE_OK
        while done < n and code == L.CODE_OK:
            throttle[done] = controller(previous, float(reference[done]))
            k, code = self.bench.step_arrays(
                throttle[done : done + 1],
                mode[done : done + 1],
                setpoint[done : done + 1],
                load[done : done + 1],
                speed_noise[done : done + 1],
                flange_noise[done : done + 1],
                out,
                done,
            )
            previous = out[:, done]
            done += k
        return out[:, :done], code

    def _run_block(self, n: int) -> np.ndarray:
        snap = self.bench.snapshot()
        inputs = self._inputs(n)
        if self._controller is not None and self.state in OPERATING:
            block, code = self._closed_loop(inputs)
        else:
            block, code = self.bench.advance(*inputs)
        rows = block.T.copy()
        # the alarm list keeps recording in the safe state; reactions are moot there
        alarms, firing = self.monitor.scan(
            rows,
            engine_speed_control=self._controller is not None and self.state in OPERATING and self.demand.engine_mode == "speed",
            ignore=frozenset() if self.state in OPERATING else SAFE_STATE_MOOT,
        )
        if self.state not in OPERATING:
            firing = None
        for a in alarms:
            self.events.append(
                {
                    "time_s": a.time_s,
                    "kind": "alarm",
                    "limit": a.limit,
                    "level": a.level,
                    "alarm_id": a.id,
                    "message": f"{a.limit} {a.level}: {a.channel} {a.value:.1f} {a.unit} beyond {a.limit_value:g} {a.unit}",
                }
            )
        if firing is not None and firing.index + 1 < len(rows):
            # re-simulate up to the firing sample; the safe state starts with the next one
            self.bench.restore(snap)
            m = firing.index + 1
            block, code = self.bench.advance(inputs[0][:m], inputs[1][:m], inputs[2][:m], inputs[3][:m])
            rows = block.T.copy()
        elif self._safe_coasting and self.state not in OPERATING:
            below = np.flatnonzero(rows[:, L.O_SPEED] < self.braking_limit_rpm())
            if below.size:  # braking starts with the sample after the first one below the limit, whatever the chunks
                if below[0] + 1 < len(rows):
                    self.bench.restore(snap)
                    m = int(below[0]) + 1
                    block, code = self.bench.advance(inputs[0][:m], inputs[1][:m], inputs[2][:m], inputs[3][:m])
                    rows = block.T.copy()
                self._safe_coasting = False
                self.events.append(
                    {
                        "time_s": float(rows[-1, L.O_TIME]) + self.bench.dt_s,
                        "kind": "state",
                        "by": "server",
                        "message": f"safe state: below {self.braking_limit_rpm():.0f} rpm the dyno brakes to "
                        f"{self.config.safe_state.safe_speed_rpm:g} rpm",
                    }
                )
        self._keep(rows)
        if code == L.CODE_NONFINITE:
            self.fail("non-finite simulator state (NaN or inf) detected")
        elif firing is not None:
            a = firing.alarm
            detail = (
                f"{a.limit} trip at {a.time_s:.3f} s: {a.channel} {a.value:.1f} {a.unit} beyond {a.limit_value:g} {a.unit}"
                f" (delay {self.monitor.limits[a.limit].delay_s:g} s)"
            )
            if firing.reaction == "e_stop":
                self._enter_safe("e_stopped", detail, f"limit:{a.limit}", dyno_off=True)
            else:
                self._enter_safe("tripped", detail, f"limit:{a.limit}", dyno_off=a.limit in DYNO_LIMITS)
        return rows

    def _keep(self, rows: np.ndarray) -> None:
        self._blocks.append(rows)
        if len(rows):
            for ev in self._flag_events.feed(rows[:, L.O_TIME], rows[:, L.O_FLAGS]):
                self.events.append(ev)
                if ev["kind"] in ("current_clamp", "voltage_clamp"):
                    # an earlier episode of this clamp ended before this one began: clear it first
                    self._clamps_cleared(rows[rows[:, L.O_TIME] < float(ev["time_s"])])  # type: ignore[arg-type]
                    k = int(np.searchsorted(rows[:, L.O_TIME], float(ev["time_s"])))  # type: ignore[arg-type]
                    d = self.bench.params.dyno
                    if ev["kind"] == "current_clamp":
                        # the clamp acts on the current the period ends with: the next sample's
                        self.monitor.add_clamp(
                            float(ev["time_s"]),  # type: ignore[arg-type]
                            "current_clamp",
                            float(rows[min(len(rows) - 1, k + 1), L.O_CURRENT]),
                            d.current_limit_a,
                            "A",
                        )
                    else:
                        # what was clamped: the voltage the dyno's controller demanded in that period
                        self.monitor.add_clamp(
                            float(ev["time_s"]),  # type: ignore[arg-type]
                            "voltage_clamp",
                            float(rows[k, L.O_V_DEMAND]),
                            d.bus_voltage_v,
                            "V",
                        )
            self._clamps_cleared(rows)

    def _clamps_cleared(self, rows: np.ndarray) -> None:
        """Clear the clamp episodes that ended in ``rows``, each with an ``alarm_cleared`` event."""
        for a in self.monitor.track_clamps(rows):
            self.events.append(
                {
                    "time_s": a.cleared_time_s,
                    "kind": "alarm_cleared",
                    "limit": a.limit,
                    "level": a.level,
                    "alarm_id": a.id,
                    "message": f"{a.limit} cleared at {a.cleared_time_s:.3f} s (since {a.time_s:.3f} s)",
                }
            )

    def _enter_safe(self, cause: Literal["tripped", "e_stopped"], detail: str, by: str, *, dyno_off: bool) -> None:
        self._go(cause, detail, by, "emergency stop" if cause == "e_stopped" else "trip")
        self.safe_cause = cause  # an e-stop in the safe state after a trip makes it an e-stop
        self.safe_detail = detail if not self.safe_detail else f"{self.safe_detail}; {detail}"
        self.safe_dyno_off = dyno_off or self.safe_dyno_off
        speed_rpm = float(self.bench.state[L.S_SPEED_RAD_S]) * RAD_S_TO_RPM
        self._safe_coasting = not self.safe_dyno_off and speed_rpm >= self.braking_limit_rpm()
        self._safe_until_step = self.step + round(self.config.safe_state.tail_s / self.bench.dt_s)
        self._install_tables()
        braking = f"dyno braking to {self.config.safe_state.safe_speed_rpm:g} rpm at {self.config.safe_state.brake_rate_rpm_per_s:g} rpm/s"
        if self.safe_dyno_off:
            what = "dyno off (coasting)"
        elif self._safe_coasting:
            what = f"dyno off (coasting) down to {self.braking_limit_rpm():.0f} rpm, where it can brake within its current clamp, then {braking}"
        else:
            what = braking
        self._go(
            "safe",
            f"safe state: throttle closed, fuel cut, {what}; recording {self.config.safe_state.tail_s:g} s of coast-down",
            by,
        )
        self.events.append(
            {"time_s": self.time_s, "kind": "trip" if cause == "tripped" else "emergency_stop", "by": by, "message": detail}
        )
        if cause == "e_stopped" and not by.startswith("limit:"):  # a limit's e-stop is that limit's trip row
            rows = self.rows()
            speed = float(rows[-1, L.O_SPEED_MEAS]) if rows.size else self.bench.operating_point.speed_rpm
            self.monitor.add_emergency_stop(self.time_s, speed, by)

    def _install_tables(self) -> None:
        """Kernel constants for the present state.

        The session's limits replace the kernel's overspeed trip; the safe state cuts fuel at
        any speed and ramps the dyno setpoint.
        """
        safe = self.state in ("safe", "tripped", "e_stopped")
        rate = self.config.safe_state.brake_rate_rpm_per_s if safe else self.ramps.speed_rpm_per_s
        key = f"{safe}:{rate!r}"
        if key not in self._tables:
            base = self.bench.tables
            c = base.constants.copy()
            c[L.C_TRIP_RPM] = c[L.C_WARN_RPM] = math.inf
            c[L.C_SP_RATE_RAD_S2] = rate / RAD_S_TO_RPM
            if safe:
                c[L.C_FUEL_CUT_RPM] = -math.inf
            self._tables[key] = dataclasses.replace(base, constants=c)
        self.bench.tables = self._tables[key]

    def rows(self) -> np.ndarray:
        """Every sample recorded so far, sample-major ``(n, N_CHANNELS)``.

        The blocks are merged in place, so repeated calls only copy what is new.
        """
        if not self._blocks:
            return np.empty((0, L.N_CHANNELS))
        if len(self._blocks) > 1:
            self._blocks[:] = [np.concatenate(self._blocks)]
        return self._blocks[0]


def _design_engine_control(config: LiveConfig) -> EngineControl | None:
    """The engine's controllers, designed when the config asks for them (the control stack loads only then)."""
    if config.engine_control is None:
        return None
    from engine_core.live.engine_control import EngineControl

    return EngineControl.design_for(config)


def _limit_specs(config: LiveConfig) -> list[LimitSpec]:
    specs = {
        "overspeed": LimitSpec(
            "overspeed", config.limits.overspeed_warning_rpm, config.limits.overspeed_trip_rpm, 0.0, "safe_state"
        )
    }
    for lim in config.test_limits:
        specs[lim.name] = LimitSpec(lim.name, lim.warning, lim.trip, lim.delay_s, lim.reaction)
    return list(specs.values())


def replay(config: LiveConfig, log: list[dict[str, Any]], *, until_step: int | None = None) -> LiveSession:
    """Re-run a session from its action log: the same config and seed give the same rows bit for bit.

    Each logged action is applied at the sample it took effect at in the original.
    """
    session = LiveSession.start(config, by=str(log[0]["by"]) if log else "operator")
    for entry in log:
        step = int(entry["step"])
        while session.step < step and session.state != "ended":
            if not len(session.advance(step - session.step)):
                break
        _apply_logged(session, entry)
    if until_step is not None:
        while session.step < until_step and session.state != "ended":
            if not len(session.advance(until_step - session.step)):
                break
    return session


def _apply_logged(session: LiveSession, entry: dict[str, Any]) -> None:
    action, by, args = entry["action"], str(entry["by"]), dict(entry.get("args", {}))
    session.log.append(dict(entry))
    if action == "command":
        session._apply_command(by=by, **args)
    elif action == "ramps":
        session._apply_ramps(RampRatesConfig(**args), by)
    elif action == "limit":
        session._apply_limit(StagedLimitConfig(**args), by)
    elif action == "pause":
        session._go("paused", "paused", by, "pause")
    elif action == "resume":
        session._go("running", "resumed", by, "resume")
    elif action == "estop":
        session._enter_safe("e_stopped", f"emergency stop by {by}", by, dyno_off=True)
    elif action == "reset":
        session._apply_reset(by)


def _describe_change(old: LiveCommand, new: LiveCommand) -> str:
    """An operator command as the event log shows it, e.g. ``throttle 5 -> 12.5 deg; dyno mode speed -> torque``."""
    parts = [
        f"{label} {a:g} -> {b:g}{unit}" if isinstance(a, float) else f"{label} {a} -> {b}"
        for label, a, b, unit in (
            ("throttle", old.throttle_deg, new.throttle_deg, " deg"),
            ("dyno mode", old.dyno_mode, new.dyno_mode, ""),
            ("speed setpoint", old.setpoint_rpm, new.setpoint_rpm, " rpm"),
            ("load torque", old.load_torque_nm, new.load_torque_nm, " Nm"),
            ("engine mode", old.engine_mode, new.engine_mode, ""),
            ("engine torque setpoint", old.engine_torque_nm, new.engine_torque_nm, " Nm"),
        )
        if a != b
    ]
    return "; ".join(parts) if parts else "no change"
