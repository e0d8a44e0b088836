"""Run configurations: one JSON document per run, ``{"kind": ..., ...}``.

The same document is what the CLI runs, what the REST API accepts and what the run
history stores.  Each kind is a pydantic model whose ``Field`` bounds encode the
physical envelope; :func:`parse_run_config` turns any validation failure into a
:class:`~engine_core.errors.ConfigError` that names the field and the allowed range.
"""

from __future__ import annotations

import json
import re
from functools import cache
from typing import Annotated, Any, Literal, get_args

import pydantic
from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from engine_core.datasets.mapping import ChannelMapping
from engine_core.datasets.spec import Preprocessing
from engine_core.errors import ConfigError
from engine_core.plant import params as P
from engine_core.text import SingleLineText, did_you_mean

#: Nyquist frequency of the fixed 1 kHz control rate [Hz].
NYQUIST_HZ = 500.0
#: Default upper bound of a run's simulated duration [s]; the server makes it a setting.
DEFAULT_MAX_DURATION_S = 600.0

ThrottleDeg = Annotated[float, Field(ge=0.0, le=90.0, description="throttle plate angle [deg], 0-90")]
SpeedRpm = Annotated[float, Field(ge=0.0, le=8000.0, description="shaft speed [rpm], 0-8000")]
TimeS = Annotated[float, Field(ge=0.0, le=86_400.0, description="time from run start [s]")]
TorqueNm = Annotated[float, Field(ge=-300.0, le=300.0, description="torque [Nm], -300..300")]
EngineTorqueNm = Annotated[
    float, Field(ge=-100.0, le=400.0, description="engine torque set-point [Nm], -100..400 (checked live against the envelope)")
]
FrequencyHz = Annotated[float, Field(gt=0.0, lt=NYQUIST_HZ, description="frequency [Hz], 0 < f < 500 (the 1 kHz Nyquist)")]


class Strict(BaseModel):
    """Base of every config model: unknown fields and NaN/inf are rejected."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


# --- throttle signals ---------------------------------------------------------------
class ConstantThrottle(Strict):
    """A fixed throttle position."""

    type: Literal["constant"] = "constant"
    value_deg: ThrottleDeg = 5.0


class StepsThrottle(Strict):
    """Throttle steps: ``initial_deg``, then each ``[time_s, throttle_deg]`` from its time on."""

    type: Literal["steps"]
    initial_deg: ThrottleDeg = 5.0
    steps: list[tuple[TimeS, ThrottleDeg]] = Field(default_factory=list, max_length=10_000)


class RampThrottle(Strict):
    """A linear throttle ramp from ``start_deg`` to ``end_deg``."""

    type: Literal["ramp"]
    start_deg: ThrottleDeg
    end_deg: ThrottleDeg
    start_s: TimeS = 0.0
    end_s: TimeS = 1.0

    @model_validator(mode="after")
    def _ordered(self) -> RampThrottle:
        if self.end_s <= self.start_s:
            raise ValueError("end_s must be greater than start_s")
        return self


class ExcitationBase(Strict):
    """An identification excitation added to ``offset_deg`` from ``start_s`` on."""

    offset_deg: ThrottleDeg = 5.0
    amplitude_deg: Annotated[float, Field(ge=0.0, le=45.0, description="excitation amplitude [deg], 0-45")] = 1.0
    start_s: TimeS = 0.0

    @model_validator(mode="after")
    def _within_plate_range(self) -> ExcitationBase:
        lo, hi = self.offset_deg - self.amplitude_deg, self.offset_deg + self.amplitude_deg
        if lo < 0.0 or hi > 90.0:
            raise ValueError(f"offset_deg ± amplitude_deg spans {lo:g}..{hi:g} deg; it must stay within 0-90 deg")
        return self


class ChirpThrottle(ExcitationBase):
    """The paper's chirp (Eq. 18) added to a throttle offset."""

    type: Literal["chirp"]
    start_hz: FrequencyHz = 0.1
    end_hz: FrequencyHz = 10.0
    duration_s: Annotated[float, Field(gt=0.0, le=3600.0)] = 20.0


class MultisineThrottle(ExcitationBase):
    """A multisine excitation: tones between ``min_hz`` and ``max_hz`` with Schroeder phases."""

    type: Literal["multisine"]
    min_hz: FrequencyHz = 0.1
    max_hz: FrequencyHz = 10.0
    n_tones: Annotated[int, Field(ge=1, le=200)] = 20
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0


class PrbsThrottle(ExcitationBase):
    """A pseudo-random binary sequence of ``bit_time_s`` bits around the offset."""

    type: Literal["prbs"]
    bit_time_s: Annotated[float, Field(ge=0.002, le=60.0, description="bit length [s], >= 2 samples")] = 0.05
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0


class TableThrottle(Strict):
    """Throttle by table: ``[time_s, throttle_deg]`` points, linearly interpolated."""

    type: Literal["table"]
    points: list[tuple[TimeS, ThrottleDeg]] = Field(min_length=1, max_length=100_000)


ThrottleSignal = Annotated[
    ConstantThrottle | StepsThrottle | RampThrottle | ChirpThrottle | MultisineThrottle | PrbsThrottle | TableThrottle,
    Field(discriminator="type"),
]


# --- dyno load profiles (torque mode) -------------------------------------------------
class ConstantLoad(Strict):
    """A constant load torque on the dyno's torque command."""

    type: Literal["constant"] = "constant"
    torque_nm: TorqueNm = 0.0


class RampLoad(Strict):
    """A linear load ramp (the paper's cruise test, Fig. 17-18)."""

    type: Literal["ramp"]
    start_nm: TorqueNm = 10.0
    end_nm: TorqueNm = 70.0
    start_s: TimeS = 2.0
    end_s: TimeS = 12.0

    @model_validator(mode="after")
    def _ordered(self) -> RampLoad:
        if self.end_s <= self.start_s:
            raise ValueError("end_s must be greater than start_s")
        return self


class StepsLoad(Strict):
    """Load steps: ``initial_nm``, then each ``[time_s, torque_nm]`` from its time on."""

    type: Literal["steps"]
    initial_nm: TorqueNm = 10.0
    steps: list[tuple[TimeS, TorqueNm]] = Field(default_factory=list, max_length=10_000)


class SineLoad(Strict):
    """A sinusoidal load around ``offset_nm``."""

    type: Literal["sine"]
    offset_nm: TorqueNm = 40.0
    amplitude_nm: Annotated[float, Field(ge=0.0, le=150.0)] = 10.0
    frequency_hz: FrequencyHz = 0.2
    start_s: TimeS = 0.0


class TableLoad(Strict):
    """Load by table: ``[time_s, torque_nm]`` points, linearly interpolated."""

    type: Literal["table"]
    points: list[tuple[TimeS, TorqueNm]] = Field(min_length=1, max_length=100_000)


LoadProfile = Annotated[
    ConstantLoad | RampLoad | StepsLoad | SineLoad | TableLoad,
    Field(discriminator="type"),
]


class DynoEvent(Strict):
    """A scheduled change of dyno mode and/or setpoint; changes are bumpless."""

    time_s: TimeS
    mode: Literal["speed", "torque", "off"] | None = None
    setpoint_rpm: SpeedRpm | None = None


class DynoConfig(Strict):
    """The dyno: its mode (speed or torque control, or off), speed set-point, load profile and timed events."""

    mode: Literal["speed", "torque", "off"] = "speed"
    setpoint_rpm: SpeedRpm = 2000.0
    ramp_rate_rpm_per_s: Annotated[float, Field(ge=0.0, le=100_000.0, description="setpoint rate limit [rpm/s], 0 = step")] = 0.0
    load: LoadProfile = Field(default_factory=ConstantLoad)
    events: list[DynoEvent] = Field(default_factory=list, max_length=1000)


class InitialConfig(Strict):
    """Operating point the run starts from, in steady state.

    ``throttle_deg = None`` starts at the throttle signal's value at t = 0, so a run
    begins without a start-up transient.
    """

    throttle_deg: ThrottleDeg | None = None
    speed_rpm: Annotated[float, Field(ge=100.0, le=8000.0, description="initial speed [rpm], 100-8000")] = 2000.0


class NoiseConfig(Strict):
    """Sensor noise and quantisation of the bench's measurements."""

    speed_noise_rpm: Annotated[float, Field(ge=0.0, le=100.0)] = 0.0
    speed_quantization_rpm: Annotated[float, Field(ge=0.0, le=100.0)] = 0.0
    flange_noise_nm: Annotated[float, Field(ge=0.0, le=100.0)] = 0.0
    flange_cutoff_hz: FrequencyHz = 200.0
    flange_engine_inertia_kgm2: Annotated[float, Field(ge=0.0, le=10.0)] = 0.0


class LimitsConfig(Strict):
    """The bench run's overspeed warning and trip (a live session has staged limits instead)."""

    overspeed_warning_rpm: Annotated[float, Field(gt=0.0, le=10_000.0)] = 5500.0
    overspeed_trip_rpm: Annotated[float, Field(gt=0.0, le=10_000.0)] = 6000.0

    @model_validator(mode="after")
    def _staged(self) -> LimitsConfig:
        if self.overspeed_warning_rpm >= self.overspeed_trip_rpm:
            raise ValueError("overspeed_warning_rpm must be below overspeed_trip_rpm")
        return self


class DynoParamsConfig(Strict):
    """The DC-motor dynamometer's parameters (paper Table 2)."""

    torque_constant_nm_per_a: Annotated[float, Field(gt=0.0, le=10.0)] = P.DynoParams.torque_constant_nm_per_a
    back_emf_constant_v_per_rad_s: Annotated[float, Field(gt=0.0, le=10.0)] = P.DynoParams.back_emf_constant_v_per_rad_s
    armature_resistance_ohm: Annotated[float, Field(gt=0.0, le=100.0)] = P.DynoParams.armature_resistance_ohm
    armature_inductance_h: Annotated[float, Field(gt=0.0, le=1.0)] = P.DynoParams.armature_inductance_h
    bus_voltage_v: Annotated[float, Field(gt=0.0, le=1000.0)] = P.DynoParams.bus_voltage_v
    current_limit_a: Annotated[float, Field(gt=0.0, le=5000.0)] = P.DynoParams.current_limit_a


class ShaftParamsConfig(Strict):
    """Rigid shaft of engine and dyno (paper Eq. 4, Table 3): inertia and viscous friction."""

    inertia_kgm2: Annotated[float, Field(gt=0.0, le=100.0)] = P.ShaftParams.inertia_kgm2
    friction_nms_per_rad: Annotated[float, Field(gt=0.0, le=10.0)] = P.ShaftParams.friction_nms_per_rad


class ControllerParamsConfig(Strict):
    """The dyno's PI speed controller (paper Table 4)."""

    proportional_v_per_rad_s: Annotated[float, Field(ge=0.0, le=100.0)] = P.DynoControllerParams.proportional_v_per_rad_s
    integral_v_per_rad: Annotated[float, Field(gt=0.0, le=100.0)] = P.DynoControllerParams.integral_v_per_rad


class EngineParamsConfig(Strict):
    """The engine parameters a calibration engineer commonly varies (others keep plant.md values)."""

    manifold_volume_m3: Annotated[float, Field(gt=0.0, le=0.05)] = P.EngineParams.manifold_volume_m3
    throttle_time_constant_s: Annotated[float, Field(ge=0.0, le=1.0)] = P.EngineParams.throttle_time_constant_s
    induction_to_power_deg: Annotated[float, Field(ge=0.0, le=720.0)] = P.EngineParams.induction_to_power_deg
    ambient_pressure_pa: Annotated[float, Field(ge=50_000.0, le=120_000.0)] = P.EngineParams.ambient_pressure_pa
    turbo_time_constant_s: Annotated[float, Field(gt=0.0, le=10.0)] = P.EngineParams.turbo_time_constant_s
    fuel_cut_speed_rpm: Annotated[float, Field(gt=0.0, le=10_000.0)] = P.EngineParams.fuel_cut_speed_rpm
    aux_friction_factor: Annotated[
        float, Field(gt=0.0, le=5.0, description="scale of the engine's friction mean effective pressure")
    ] = P.EngineParams.aux_friction_factor


class PlantConfig(Strict):
    """Every plant parameter a run may change: engine, dyno, shaft and the dyno's controller."""

    engine: EngineParamsConfig = Field(default_factory=EngineParamsConfig)
    dyno: DynoParamsConfig = Field(default_factory=DynoParamsConfig)
    shaft: ShaftParamsConfig = Field(default_factory=ShaftParamsConfig)
    controller: ControllerParamsConfig = Field(default_factory=ControllerParamsConfig)

    def to_params(self) -> P.BenchParams:
        """Frozen plant parameters with these overrides applied."""
        return P.BenchParams(
            engine=P.EngineParams(**self.engine.model_dump()),
            dyno=P.DynoParams(**self.dyno.model_dump()),
            shaft=P.ShaftParams(**self.shaft.model_dump()),
            controller=P.DynoControllerParams(**self.controller.model_dump()),
        )


def _kind_required(schema: dict[str, Any]) -> None:
    """JSON schema of a run document: ``kind`` is required (the parser refuses a document without it)."""
    kind = schema.get("properties", {}).get("kind")
    if kind is not None:
        kind.pop("default", None)
        schema["required"] = ["kind", *[r for r in schema.get("required", []) if r != "kind"]]


class RunBase(Strict):
    """What every run document has: a label and a seed (its ``kind`` names the subclass)."""

    model_config = ConfigDict(json_schema_extra=_kind_required)

    label: Annotated[SingleLineText, Field(max_length=200)] = ""
    seed: Annotated[int, Field(ge=0, le=2**63 - 1)] = 0


class BenchConfig(RunBase):
    """A bench run: plant, operating point, dyno mode, throttle signal, noise, limits."""

    kind: Literal["bench"] = "bench"
    duration_s: Annotated[float, Field(gt=0.0, le=86_400.0, description="simulated duration [s]")] = 10.0
    plant: PlantConfig = Field(default_factory=PlantConfig)
    initial: InitialConfig = Field(default_factory=InitialConfig)
    dyno: DynoConfig = Field(default_factory=DynoConfig)
    throttle: ThrottleSignal = Field(default_factory=ConstantThrottle)
    noise: NoiseConfig = Field(default_factory=NoiseConfig)
    limits: LimitsConfig = Field(default_factory=LimitsConfig)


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


class StagedLimitConfig(Strict):
    """A staged limit of a live session: warning level, trip level, delay and the trip's reaction.

    ``underspeed`` trips below its levels (trip < warning); every other limit above them
    (current, voltage and speed error on their magnitude).
    """

    name: LimitName
    warning: Annotated[float, Field(ge=-10_000.0, le=10_000.0)]
    trip: Annotated[float, Field(ge=-10_000.0, le=10_000.0)]
    delay_s: Annotated[float, Field(ge=0.0, le=60.0, description="the level must be exceeded this long before it fires [s]")] = (
        0.0
    )
    reaction: Literal["warn", "safe_state", "e_stop"] = "safe_state"

    @model_validator(mode="after")
    def _staged(self) -> StagedLimitConfig:
        if self.name == "underspeed" and not self.trip < self.warning:
            raise ValueError("trip must be below warning for underspeed")
        if self.name != "underspeed" and not self.trip > self.warning:
            raise ValueError(f"trip must be above warning for {self.name}")
        return self


#: Default staged limits of a live session (overspeed comes from ``limits``). Levels sit above
#: what the bench reaches in normal operation (plant steady states: 249 Nm at 90 deg and
#: 2500 rpm, manifold 197 kPa, boost 198 kPa); the dyno's clamps are 450 A and the 96 V bus,
#: so its trips need a sustained clamp (1 s).
DEFAULT_TEST_LIMITS: tuple[StagedLimitConfig, ...] = (
    StagedLimitConfig(name="underspeed", warning=600.0, trip=400.0, delay_s=0.5),
    StagedLimitConfig(name="engine_torque", warning=255.0, trip=280.0, delay_s=0.2),
    StagedLimitConfig(name="dyno_current", warning=400.0, trip=449.0, delay_s=1.0),
    StagedLimitConfig(name="dyno_voltage", warning=92.0, trip=95.9, delay_s=1.0),
    StagedLimitConfig(name="manifold_pressure", warning=205.0, trip=220.0, delay_s=0.5),
    StagedLimitConfig(name="boost_pressure", warning=210.0, trip=225.0, delay_s=0.5),
    StagedLimitConfig(name="speed_error", warning=150.0, trip=400.0, delay_s=2.0, reaction="warn"),
)


class SafeStateConfig(Strict):
    """What the bench does after a trip or an emergency stop."""

    tail_s: Annotated[float, Field(ge=0.0, le=600.0, description="coast-down recorded in the safe state [s]")] = 10.0
    safe_speed_rpm: Annotated[float, Field(ge=0.0, le=3000.0, description="speed the dyno brakes to [rpm]")] = 1000.0
    brake_rate_rpm_per_s: Annotated[
        float,
        Field(
            gt=0.0,
            le=100_000.0,
            description="dyno setpoint ramp while braking [rpm/s]; faster than the shaft can decelerate, so the dyno never motors it",
        ),
    ] = 10_000.0


class RampRatesConfig(Strict):
    """Rate limits of the operator's set-points; 0 applies a change at once."""

    speed_rpm_per_s: Annotated[float, Field(ge=0.0, le=100_000.0)] = 0.0
    torque_nm_per_s: Annotated[float, Field(ge=0.0, le=100_000.0)] = 0.0
    throttle_deg_per_s: Annotated[float, Field(ge=0.0, le=100_000.0)] = 0.0


class SettleConfig(Strict):
    """Wait until the speed is within ``band_rpm`` of the step's setpoint for ``hold_s``; fail after ``timeout_s``."""

    band_rpm: Annotated[float, Field(gt=0.0, le=1000.0)] = 5.0
    hold_s: Annotated[float, Field(ge=0.0, le=600.0)] = 2.0
    timeout_s: Annotated[float, Field(gt=0.0, le=3600.0)] = 30.0


DynoMode = Literal["speed", "torque", "off"]
#: What the throttle does: hold a position (``throttle``, the α of n/α and T/α), hold an engine
#: torque (``torque``, n/T: the paper's Fig. 15 loop) or hold the speed (``speed``, T/n: the cruise controller).
EngineMode = Literal["throttle", "torque", "speed"]
ENGINE_MODES: tuple[str, ...] = ("throttle", "torque", "speed")
#: The bench's mode pairs (dyno mode, engine mode): n/α, T/α, off/α, n/T, T/n.
MODE_PAIRS: dict[tuple[str, str], str] = {
    ("speed", "throttle"): "n/α",
    ("torque", "throttle"): "T/α",
    ("off", "throttle"): "off/α",
    ("speed", "torque"): "n/T",
    ("torque", "speed"): "T/n",
}


def mode_pair_error(dyno_mode: str, engine_mode: str) -> str | None:
    """Why ``(dyno_mode, engine_mode)`` is not a mode pair of the bench, or None if it is one."""
    if (dyno_mode, engine_mode) in MODE_PAIRS:
        return None
    pairs = ", ".join(f"{name} (dyno {d}, engine {e})" for (d, e), name in MODE_PAIRS.items())
    return f"dyno {dyno_mode} with engine {engine_mode} is not a mode pair of the bench; the pairs are {pairs}"


class SequenceStep(Strict):
    """One step of a test sequence: set the mode pair and set-points, ramp, settle, dwell, record.

    ``record_s`` > 0 records a stationary point: mean and standard deviation of every channel
    over the last ``record_s`` of the dwell (after the settle condition, if any, held).  In T/n
    (``dyno_mode`` torque, ``engine_mode`` speed) ``setpoint_rpm`` is the engine's speed set-point;
    in n/T ``engine_torque_nm`` is the engine's torque set-point.
    """

    label: Annotated[SingleLineText, Field(max_length=100)] = ""
    dyno_mode: DynoMode = "speed"
    engine_mode: EngineMode = "throttle"
    setpoint_rpm: SpeedRpm | None = None
    load_torque_nm: TorqueNm | None = None
    throttle_deg: ThrottleDeg | None = None
    engine_torque_nm: EngineTorqueNm | None = None
    ramps: RampRatesConfig | None = None
    settle: SettleConfig | None = None
    dwell_s: Annotated[float, Field(ge=0.0, le=3600.0, description="hold time after settling [s]")] = 5.0
    record_s: Annotated[
        float, Field(ge=0.0, le=3600.0, description="stationary point over the dwell's last record_s [s]; 0 = none")
    ] = 0.0

    @model_validator(mode="after")
    def _record_within_dwell(self) -> SequenceStep:
        if self.record_s > self.dwell_s:
            raise ValueError("record_s must not exceed dwell_s")
        problem = mode_pair_error(self.dyno_mode, self.engine_mode)
        if problem is not None:
            raise ValueError(problem)
        if self.settle is not None and "speed" not in (self.dyno_mode, self.engine_mode):
            raise ValueError("settle waits on the speed setpoint: it needs dyno_mode speed or engine_mode speed")
        if self.engine_torque_nm is not None and self.engine_mode != "torque":
            raise ValueError("engine_torque_nm is the set-point of engine_mode torque (n/T)")
        if self.throttle_deg is not None and self.engine_mode != "throttle":
            raise ValueError(f"throttle_deg is held by the engine's {self.engine_mode} control: it needs engine_mode throttle")
        return self


class ExcitationConfig(Strict):
    """Throttle excitation of an identification record, added to the operating-point throttle.

    ``amplitude_deg = None`` picks the amplitude per operating point so the torque swing is
    about ±12 Nm: the static gain falls from ~13 Nm/deg at 3-5 deg to ~5 Nm/deg at 10 deg
    (plant.md §4a), so one fixed amplitude would either starve 10 deg of signal or drive
    3-5 deg across its nonlinearity.
    """

    type: Literal["chirp", "multisine", "prbs"] = "chirp"
    amplitude_deg: Annotated[float, Field(gt=0.0, le=10.0)] | None = None
    start_hz: FrequencyHz = 0.1
    end_hz: FrequencyHz = 10.0
    duration_s: Annotated[float, Field(ge=2.0, le=600.0)] = 20.0
    n_tones: Annotated[int, Field(ge=1, le=200)] = 30
    bit_time_s: Annotated[float, Field(ge=0.002, le=10.0)] = 0.05
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0


class IdentificationConfig(RunBase):
    """Closed-loop identification (paper §3-4): dyno holds the speed, the throttle is excited."""

    kind: Literal["identification"] = "identification"
    speed_rpm: Annotated[float, Field(ge=800.0, le=3500.0, description="dyno speed reference [rpm], 800-3500")] = 2000.0
    throttle_deg: Annotated[float, Field(ge=1.0, le=30.0, description="operating-point throttle [deg], 1-30")] = 5.0
    excitation: ExcitationConfig = Field(default_factory=ExcitationConfig)
    validation: list[Literal["chirp", "steps"]] = Field(default=["chirp", "steps"], max_length=2)
    methods: list[Literal["ss", "narx", "hw", "tf"]] = Field(default=["ss", "narx", "hw", "tf"], min_length=1, max_length=4)
    output: Literal["reconstructed", "flange"] = "reconstructed"
    filter_order: Annotated[int, Field(ge=1, le=8)] = 2
    filter_cutoff_hz: Annotated[float, Field(gt=0.0, le=100.0)] = 15.0
    # 100 Hz: the models carry an explicit input delay (nk="auto", 4 samples = the 30 ms dead
    # time + part of the 20 ms ETC lag), so the rate no longer has to make the delay fit
    # inside na = nb = 2; held-out chirp/steps measured at 100 vs 50 Hz: SS 98.3/97.6 vs
    # 97.8/97.5, NARX 99.6/97.9 vs 98.2/97.5, HW 99.2/98.3 vs 98.5/98.2 (similar with noise).
    decimate_to_hz: Annotated[float, Field(ge=20.0, le=1000.0)] = 100.0
    ss_order: Annotated[int, Field(ge=1, le=8)] = 2
    max_settle_s: Annotated[float, Field(ge=0.5, le=120.0)] = 30.0
    plant: PlantConfig = Field(default_factory=PlantConfig)
    noise: NoiseConfig = Field(default_factory=NoiseConfig)

    @model_validator(mode="after")
    def _sweep(self) -> IdentificationConfig:
        if self.excitation.end_hz <= self.excitation.start_hz:
            raise ValueError("excitation.end_hz must exceed excitation.start_hz")
        if self.excitation.end_hz >= 0.4 * self.decimate_to_hz:
            raise ValueError(f"excitation.end_hz must stay below 0.4 x decimate_to_hz = {0.4 * self.decimate_to_hz:g} Hz")
        return self


class DobConfig(Strict):
    """Disturbance-observer settings (paper §7)."""

    q_cutoff_hz: Annotated[float, Field(gt=0.0, le=100.0, description="Q filter cutoff [Hz]")] = 5.0
    q_order: Annotated[int, Field(ge=1, le=8)] | None = None
    # "scheduled" (one G_idsm per scheduling point, blended like the gains) measured better
    # than the paper's single 5 deg model: combined-loop Ms <= 2.32 at 3/5/10 deg against
    # 7.8 at 10 deg, and 9.5 / 3.8 rpm against 9.6 / 5.1 rpm on the paper's ramps.
    model: Literal["single", "scheduled"] = "scheduled"
    # Flag bound of the combined loop PID + DOB: Ms <= 2.5 still guarantees a gain margin of
    # Ms/(Ms-1) = 1.67 (4.4 dB) and a phase margin of 2 asin(1/(2 Ms)) = 23 deg; the observer
    # necessarily costs robustness, so the PID's 1.5 would flag every design.
    combined_ms_max: Annotated[float, Field(ge=1.05, le=10.0, description="combined-loop Ms above which a point is flagged")] = (
        2.5
    )


ControllerKind = Literal[
    "fixed_pid", "gain_scheduled", "gain_scheduled_dob", "gain_scheduled_dob_measured", "gain_scheduled_matched_ms"
]
#: The paper's load ramps (§6): 10 -> 70 Nm and 70 -> 10 Nm in 10 s, after 2 s at the start load.
PAPER_RAMP_UP = RampLoad(type="ramp", start_nm=10.0, end_nm=70.0, start_s=2.0, end_s=12.0)
PAPER_RAMP_DOWN = RampLoad(type="ramp", start_nm=70.0, end_nm=10.0, start_s=2.0, end_s=12.0)


class PointGains(Strict):
    """Hand-set (tuner-saved) PID gains of one scheduling point; they replace its tuned gains."""

    throttle_deg: Annotated[float, Field(ge=1.0, le=30.0)]
    kp_deg_per_rpm: Annotated[float, Field(ge=0.0, le=10.0)]
    ki_deg_per_rpm_s: Annotated[float, Field(ge=0.0, le=100.0)]
    kd_deg_s_per_rpm: Annotated[float, Field(ge=0.0, le=10.0)] = 0.0
    derivative_filter_s: Annotated[float, Field(gt=0.0, le=1.0)] = 0.01


class CruiseDesignConfig(Strict):
    """How the cruise controllers are designed: scheduling points, robustness bound, DOB."""

    speed_rpm: Annotated[float, Field(ge=800.0, le=3500.0)] = 2000.0
    schedule_throttle_deg: list[Annotated[float, Field(ge=1.0, le=30.0)]] = Field(
        default=[3.0, 5.0, 10.0], min_length=1, max_length=6
    )
    fixed_throttle_deg: Annotated[float, Field(ge=1.0, le=30.0)] = 5.0
    ms_max: Annotated[float, Field(ge=1.05, le=4.0, description="sensitivity-peak bound of every tuned loop")] = 1.5
    derivative: bool = True
    off_grid_rule: Literal["clamp", "extrapolate"] = "clamp"
    dob: DobConfig = Field(default_factory=DobConfig)
    max_throttle_deg: Annotated[float, Field(gt=1.0, le=74.0)] = 30.0
    throttle_rate_deg_per_s: Annotated[float, Field(gt=0.0, le=10_000.0)] = 200.0
    # First-order low-pass on the encoder speed the controllers see [Hz]: keeps 0.5 rpm of
    # encoder noise, amplified by the observer's G_sys^-1 G_idsm^-1, from saturating the
    # throttle rate limit (which rectifies noise into a slow speed wander).
    speed_filter_hz: Annotated[float, Field(gt=0.0, le=500.0)] = 40.0
    plant: PlantConfig = Field(default_factory=PlantConfig)
    noise: NoiseConfig = Field(default_factory=NoiseConfig)

    gains: list[PointGains] = Field(
        default_factory=list,
        max_length=6,
        description="hand-set gains of scheduling points (the tuner's); other points are tuned",
    )

    @model_validator(mode="after")
    def _points(self) -> CruiseDesignConfig:
        if any(b <= a for a, b in zip(self.schedule_throttle_deg, self.schedule_throttle_deg[1:], strict=False)):
            raise ValueError("schedule_throttle_deg must increase strictly")
        seen: set[float] = set()
        for k, g in enumerate(self.gains):
            if g.throttle_deg not in self.schedule_throttle_deg:
                raise ValueError(
                    f"gains.{k}.throttle_deg {g.throttle_deg:g} deg is not a scheduling point "
                    f"({', '.join(f'{a:g}' for a in self.schedule_throttle_deg)} deg)"
                )
            if g.throttle_deg in seen:
                raise ValueError(f"gains.{k}.throttle_deg {g.throttle_deg:g} deg has gains already: one set per scheduling point")
            seen.add(g.throttle_deg)
        return self


SpeedControllerKind = Literal["fixed_pid", "gain_scheduled", "gain_scheduled_dob", "tuned"]


class EngineControlConfig(CruiseDesignConfig):
    """The engine's closed-loop modes of a live session: the speed controller (T/n) and the torque PI (n/T).

    Both are designed at session start on the scheduling points' models (``model_ids``: stored
    SS and TF models, which must pass the model quality gate; points without them are
    identified first), with the session's own plant and noise (a live config fills them in).  ``speed_controller`` picks the
    cruise controller of T/n: ``tuned`` is the gain schedule with the tuner's saved ``gains``.
    The torque PI is tuned on the SS model of the scheduling point nearest ``fixed_throttle_deg``
    by the cruise PIDs' rule (largest ki under ``Ms <= torque_ms_max``), as the validation loop's.
    """

    mode: EngineMode = Field(default="throttle", description="engine mode at the start")
    speed_controller: SpeedControllerKind = "gain_scheduled"
    torque_ms_max: Annotated[float, Field(ge=1.05, le=4.0, description="sensitivity-peak bound of the torque PI")] = 1.5
    model_ids: list[Annotated[str, Field(max_length=64)]] = Field(
        default_factory=list,
        max_length=14,
        description="stored SS and TF models (GET /api/models) of scheduling points; points without both are identified",
    )
    models: list[dict[str, Any]] = Field(
        default_factory=list, max_length=14, description="embedded model documents; the server fills these from model_ids"
    )

    @model_validator(mode="after")
    def _tuned_gains(self) -> EngineControlConfig:
        if self.speed_controller == "tuned" and not self.gains:
            raise ValueError("speed_controller tuned uses the tuner's saved gains: give gains")
        if self.gains and self.speed_controller != "tuned":
            raise ValueError("gains are the tuner's saved gains of speed_controller tuned")
        return self


class LiveConfig(RunBase):
    """An interactive bench session paced to real time; the operator commands it over REST."""

    kind: Literal["live"] = "live"
    realtime_factor: Annotated[float, Field(ge=0.1, le=100.0, description="simulated s per wall-clock s, 0.1-100")] = 1.0
    max_duration_s: Annotated[float, Field(gt=0.0, le=86_400.0, description="session ends after this simulated time [s]")] = 600.0
    plant: PlantConfig = Field(default_factory=PlantConfig)
    initial: InitialConfig = Field(default_factory=InitialConfig)
    dyno: DynoConfig = Field(default_factory=DynoConfig)
    noise: NoiseConfig = Field(default_factory=NoiseConfig)
    limits: LimitsConfig = Field(default_factory=LimitsConfig)
    test_limits: list[StagedLimitConfig] = Field(default_factory=lambda: list(DEFAULT_TEST_LIMITS), max_length=16)
    safe_state: SafeStateConfig = Field(default_factory=SafeStateConfig)
    ramps: RampRatesConfig | None = Field(
        default=None, description="set-point ramps; default: dyno.ramp_rate_rpm_per_s for speed, steps otherwise"
    )
    sequence: list[SequenceStep] = Field(
        default_factory=list, max_length=500, description="steps run live (empty: commanded by hand)"
    )
    engine_control: EngineControlConfig | None = Field(
        default=None, description="the engine's torque (n/T) and speed (T/n) control; none: throttle position only"
    )

    @model_validator(mode="before")
    @classmethod
    def _engine_control_on_the_session_plant(cls, data: Any) -> Any:
        """The engine's controllers are designed on the session's own plant and noise."""
        if not (isinstance(data, dict) and isinstance(data.get("engine_control"), dict)):
            return data
        ec = dict(data["engine_control"])
        for name, model in (("plant", PlantConfig), ("noise", NoiseConfig)):
            session = data.get(name, {})
            if name in ec and model.model_validate(ec[name]) != model.model_validate(session):
                raise ValueError(
                    f"engine_control.{name} differs from the session's {name}: the controllers are designed on the session's own"
                )
            ec[name] = session
        return {**data, "engine_control": ec}

    @model_validator(mode="after")
    def _interactive(self) -> LiveConfig:
        if self.dyno.events:
            raise ValueError("dyno.events are for batch runs; a live session is commanded over REST")
        names = [lim.name for lim in self.test_limits]
        if len(set(names)) != len(names):
            raise ValueError("test_limits name each limit once")
        mode = self.engine_control.mode if self.engine_control is not None else "throttle"
        problem = mode_pair_error(self.dyno.mode, mode)
        if problem is not None:
            raise ValueError(f"engine_control.mode is {mode}, but {problem}")
        if self.engine_control is None:
            for k, step in enumerate(self.sequence):
                if step.engine_mode != "throttle":
                    raise ValueError(
                        f"sequence.{k}.engine_mode {step.engine_mode} needs engine_control (the controllers' design)"
                    )
        return self


class SequenceConfig(LiveConfig):
    """A test sequence run as a batch (unpaced): the live session's bench, limits and steps."""

    kind: Literal["sequence"] = "sequence"  # type: ignore[assignment]

    @model_validator(mode="after")
    def _has_steps(self) -> SequenceConfig:
        if not self.sequence:
            raise ValueError("sequence needs at least one step")
        return self


class ReplayConfig(LiveConfig):
    """A live session replayed from its action log (the Rerun of a live run), unpaced.

    The same config, seed and log give the original's samples bit for bit up to ``until_step``.
    """

    kind: Literal["replay"] = "replay"  # type: ignore[assignment]
    replay_of: Annotated[str, Field(max_length=64)] = ""
    action_log: list[dict[str, Any]] = Field(default_factory=list, max_length=100_000)
    until_step: Annotated[int, Field(ge=0, le=86_400_000, description="samples to reproduce")] = 0


class CruiseConfig(RunBase, CruiseDesignConfig):
    """Cruise control (paper §6-7): dyno in torque mode applies the load, throttle holds the speed."""

    kind: Literal["cruise"] = "cruise"
    duration_s: Annotated[float, Field(gt=0.0, le=600.0)] = 30.0
    load: LoadProfile = Field(default_factory=lambda: PAPER_RAMP_UP)
    controllers: list[ControllerKind] = Field(
        default=["fixed_pid", "gain_scheduled", "gain_scheduled_dob"], min_length=1, max_length=5
    )
    band_rpm: Annotated[float, Field(gt=0.0, le=500.0, description="recovery band around the reference [rpm]")] = 5.0
    robustness: bool = Field(
        default=False, description="also run the robustness table (GS, GS + DOB, fixed PID on perturbed plants)"
    )
    model_ids: list[Annotated[str, Field(max_length=64)]] = Field(
        default_factory=list,
        max_length=14,
        description="stored SS and TF models (GET /api/models) of scheduling points; points without both are identified",
    )
    models: list[dict[str, Any]] = Field(
        default_factory=list, max_length=14, description="embedded model documents; the server fills these from model_ids"
    )

    @field_validator("load")
    @classmethod
    def _envelope(cls, load: Any, info: ValidationInfo) -> Any:
        import numpy as np

        from engine_core.simulation import load_signal

        duration = float(info.data.get("duration_s", 30.0))
        plant = info.data.get("plant") or PlantConfig()
        torque = load_signal(load, np.arange(0.0, duration, 1e-3))
        limit = plant.dyno.torque_constant_nm_per_a * plant.dyno.current_limit_a
        if np.max(np.abs(torque)) > limit:
            raise ValueError(
                f"load reaches {np.max(np.abs(torque)):.1f} Nm; the dyno's envelope is ±{limit:.1f} Nm (Kt x current limit)"
            )
        return load


class ValidationConfig(RunBase):
    """Closed-loop validation (paper §5, Fig. 15): a torque PI drives the throttle."""

    kind: Literal["validation"] = "validation"
    speed_rpm: Annotated[float, Field(ge=800.0, le=3500.0)] = 2000.0
    throttle_deg: Annotated[float, Field(ge=1.0, le=30.0, description="operating point the models are identified at")] = 5.0
    methods: list[Literal["ss", "narx", "hw"]] = Field(default=["ss", "narx", "hw"], min_length=1, max_length=3)
    sequences: list[Literal["full_range", "60_74_nm", "63_64_nm"]] = Field(
        default=["full_range", "60_74_nm", "63_64_nm"], max_length=3
    )
    user_steps: list[tuple[TimeS, Annotated[float, Field(ge=0.0, le=200.0)]]] = Field(default_factory=list, max_length=1000)
    model_ids: list[Annotated[str, Field(max_length=64)]] = Field(
        default_factory=list,
        max_length=3,
        description="stored models (GET /api/models) to validate instead of identifying new ones",
    )
    models: list[dict[str, Any]] = Field(
        default_factory=list, max_length=3, description="embedded model documents; the server fills these from model_ids"
    )
    # The torque PI: tuned on the SS model by the cruise PIDs' rule (max ki under Ms <= ms_max)
    # unless both gains are given.
    kp_deg_per_nm: Annotated[float, Field(ge=0.0, le=10.0)] | None = None
    ki_deg_per_nm_s: Annotated[float, Field(gt=0.0, le=100.0)] | None = None
    ms_max: Annotated[float, Field(ge=1.05, le=4.0, description="sensitivity-peak bound of the tuned torque PI")] = 1.5
    plant: PlantConfig = Field(default_factory=PlantConfig)
    noise: NoiseConfig = Field(default_factory=NoiseConfig)

    @model_validator(mode="after")
    def _something_to_run(self) -> ValidationConfig:
        if not self.sequences and not self.user_steps:
            raise ValueError("user_steps are needed when sequences is empty: nothing to validate")
        if (self.kp_deg_per_nm is None) != (self.ki_deg_per_nm_s is None):
            raise ValueError(
                "ki_deg_per_nm_s and kp_deg_per_nm are given together (hand-tuned PI) or both left out (tuned to ms_max)"
            )
        return self


class PaperConfig(RunBase, CruiseDesignConfig):
    """The paper's whole pipeline with its settings, in one run."""

    kind: Literal["paper"] = "paper"


class DatasetIdentificationConfig(RunBase):
    """Identification of a stored dataset (a measurement): mapping, preprocessing, methods."""

    kind: Literal["dataset_identification"] = "dataset_identification"
    dataset_id: Annotated[str, Field(min_length=1, max_length=64, description="id of a stored dataset (GET /api/datasets)")]
    mapping: ChannelMapping | None = Field(default=None, description="channel roles; default the dataset's stored mapping")
    preprocessing: Preprocessing = Field(default_factory=Preprocessing)
    methods: list[Literal["ss", "narx", "hw", "tf"]] = Field(default=["ss", "tf"], min_length=1, max_length=4)
    ss_order: Annotated[int, Field(ge=1, le=10)] | None = Field(default=None, description="None = chosen on the validation range")
    nk: Annotated[int, Field(ge=0, le=200)] | Literal["auto"] = Field(default="auto", description="input delay [samples]")
    dataset_file: Annotated[str, Field(max_length=4096)] | None = Field(
        default=None, description="filled in by the server from dataset_id; clients cannot send it"
    )


#: Most members one sweep may have.
MAX_SWEEP_MEMBERS = 10_000
#: A varied field: the dotted path of a field of the base run document (``plant.shaft.inertia_kgm2``).
FieldPath = Annotated[str, Field(pattern=r"^[a-z_][a-z0-9_]*(\.[a-z_][a-z0-9_]*)*$", max_length=200)]
SweepValue = float | int | bool | str


class UniformDistribution(Strict):
    """A uniform distribution on ``[low, high]`` (Monte Carlo sweeps)."""

    type: Literal["uniform"] = "uniform"
    low: float
    high: float

    @model_validator(mode="after")
    def _ordered(self) -> UniformDistribution:
        if self.high < self.low:
            raise ValueError(f"high ({self.high:g}) must not be below low ({self.low:g})")
        return self


class NormalDistribution(Strict):
    """A normal distribution ``N(mean, std)`` (Monte Carlo sweeps)."""

    type: Literal["normal"] = "normal"
    mean: float
    std: Annotated[float, Field(ge=0.0)]


Distribution = Annotated[UniformDistribution | NormalDistribution, Field(discriminator="type")]


class MonteCarloConfig(Strict):
    """Monte Carlo members: each varied field drawn from its distribution (rng seeded by the sweep's seed)."""

    samples: Annotated[int, Field(ge=1, le=MAX_SWEEP_MEMBERS, description="number of members")]
    distributions: dict[FieldPath, Distribution] = Field(min_length=1, max_length=16)


class SweepConfig(RunBase):
    """A sweep: one base run document (any batch kind) run once per member, with some fields varied.

    ``grid`` gives lists of values (members = their Cartesian product, fields in the order given);
    ``monte_carlo`` gives distributions and a sample count.  Exactly one of the two.
    """

    kind: Literal["sweep"] = "sweep"
    base: dict[str, Any] = Field(
        description="the run document every member starts from (kind bench, identification, validation or cruise)"
    )
    grid: dict[FieldPath, list[SweepValue]] = Field(default_factory=dict, max_length=16)
    monte_carlo: MonteCarloConfig | None = None
    keep_signals: bool = Field(default=False, description="store every member as its own run with its signals")
    batch_size: Annotated[int, Field(ge=1, le=1000)] | None = Field(
        default=None, description="members per task sent to a worker; default: enough batches to keep every worker busy"
    )

    @model_validator(mode="after")
    def _one_design(self) -> SweepConfig:
        if bool(self.grid) == (self.monte_carlo is not None):
            raise ValueError("give exactly one of grid (lists of values) or monte_carlo (distributions and samples)")
        for path, values in self.grid.items():
            if not values:
                raise ValueError(f"grid.{path} has no values")
        n = 1
        for values in self.grid.values():
            n *= len(values)
        if n > MAX_SWEEP_MEMBERS:
            raise ValueError(f"the grid has {n} members; at most {MAX_SWEEP_MEMBERS} are allowed")
        kind = self.base.get("kind") if isinstance(self.base, dict) else None
        if kind not in ("bench", "identification", "validation", "cruise"):
            raise ValueError(f"base.kind must be bench, identification, validation or cruise, not {kind!r}")
        return self


AnyRunConfig = (
    BenchConfig
    | LiveConfig
    | SequenceConfig
    | ReplayConfig
    | IdentificationConfig
    | ValidationConfig
    | CruiseConfig
    | PaperConfig
    | DatasetIdentificationConfig
    | SweepConfig
)
RunConfig = Annotated[AnyRunConfig, Field(discriminator="kind")]
#: The run kinds, the one source of ``RUN_KINDS`` and of the ``kind`` enum the REST API publishes.
RunKindName = Literal[
    "bench",
    "live",
    "sequence",
    "replay",
    "identification",
    "validation",
    "cruise",
    "paper",
    "dataset_identification",
    "sweep",
]
RUN_KINDS: tuple[str, ...] = get_args(RunKindName)

_adapter: pydantic.TypeAdapter[Any] = pydantic.TypeAdapter(RunConfig)


def _field_path(doc: Any, loc: tuple[Any, ...]) -> str:
    """Dotted field path of a pydantic error location, without discriminator tags.

    Pydantic puts a tagged union's tag right after the field holding the union; it is
    skipped once per node even when a field has the same name (``steps`` of a steps signal).
    """
    parts: list[str] = []
    node = doc
    tag_skipped = False
    for part in loc:
        is_tag = isinstance(node, dict) and part in (node.get("kind"), node.get("type"))
        if is_tag and not tag_skipped:
            tag_skipped = True
            continue
        tag_skipped = False
        if (isinstance(node, dict) and part in node) or (isinstance(node, list) and isinstance(part, int) and part < len(node)):
            parts.append(str(part))
            node = node[part]
        else:
            parts.append(str(part))
            node = None
    return ".".join(parts)


def config_error_from_pydantic(doc: Any, exc: pydantic.ValidationError) -> ConfigError:
    """The first validation error as a :class:`ConfigError` naming field and allowed range."""
    err = exc.errors()[0]
    path = _field_path(doc, tuple(err["loc"]))
    msg = str(err["msg"])
    if err["type"] == "union_tag_invalid":
        ctx = err.get("ctx", {})
        tag = str(ctx.get("discriminator", "kind")).strip("'")
        path = f"{path}.{tag}" if path else tag
        msg = f"unknown value {ctx.get('tag')!r}; allowed: {ctx.get('expected_tags')}"
    elif err["type"] == "value_error":
        # Model validators start their message with the offending field's (dotted) name.
        msg = msg.removeprefix("Value error, ")
        named = re.match(r"([a-z][a-z0-9_]*(?:\.[a-z0-9_]+)+|[a-z][a-z0-9]*_[a-z0-9_]*) ", msg)
        if named:
            path = f"{path}.{named.group(1)}" if path else named.group(1)
    elif err["type"] == "union_tag_not_found":
        tag = str(err.get("ctx", {}).get("discriminator", "type")).strip("'")
        path = f"{path}.{tag}" if path else tag
        msg = "missing discriminator field"
    elif err["type"] == "extra_forbidden":
        key = path.rsplit(".", 1)[-1]
        known = _fields_at(tuple(err["loc"])[:-1]) or _config_field_names()
        msg = "unknown field, not permitted" + did_you_mean(key, known)
    else:
        pair = _PAIR_FIELDS.search(path)
        if pair:
            value = "torque_nm" if "load" in path or pair.group(1) == "user_steps" else "throttle_deg"
            msg = f"each entry of {pair.group(1)} is a pair [time_s, {value}]: {msg}"
    return ConfigError(path or "<root>", msg)


#: Fields that are lists of ``[time_s, value]`` pairs (``throttle.steps.3``, ``dyno.load.points.0.1``).
_PAIR_FIELDS = re.compile(r"(?:^|\.)(steps|points|user_steps)\.\d+(?:\.\d+)?$")


def _fields_at(loc: tuple[Any, ...]) -> tuple[str, ...]:
    """The field names of the object at pydantic error location ``loc`` (the run kind's tag first).

    Empty when the location cannot be followed in the schema (a union without a tag, say).
    """
    schema = _run_schema()
    defs = schema.get("$defs", {})

    def deref(node: dict[str, Any]) -> dict[str, Any]:
        while "$ref" in node:
            node = defs[node["$ref"].rsplit("/", 1)[-1]]
        return node

    node = deref(schema)
    for part in loc:
        mapping = node.get("discriminator", {}).get("mapping", {})
        if part in mapping:
            node = deref({"$ref": mapping[part]})
        elif part in node.get("properties", {}):
            node = deref(node["properties"][part])
        elif isinstance(part, int) and isinstance(node.get("items"), dict):
            node = deref(node["items"])
        else:
            return ()
    return tuple(node.get("properties", {}))


@cache
def _run_schema() -> dict[str, Any]:
    """The JSON schema of a run document (built once)."""
    return _adapter.json_schema()


@cache
def _config_field_names() -> tuple[str, ...]:
    """Every field name of every run-config model, for "did you mean" suggestions."""
    names: set[str] = set()

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            names.update(k for k in node.get("properties", {}) if isinstance(k, str))
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(_run_schema())
    return tuple(sorted(names))


def _json_scalar(value: Any) -> Any:
    """Numpy scalars and arrays in a document built in Python become JSON numbers and lists."""
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not a JSON value")


def parse_run_config(doc: Any, *, max_duration_s: float = DEFAULT_MAX_DURATION_S) -> AnyRunConfig:
    """Validate a run document and return its typed config.

    The document is read as JSON in pydantic's strict mode: ``"duration_s": "5"`` is refused
    (a number is wanted), while integers stand for floats.

    Raises
    ------
    ConfigError
        Naming the first offending field (dotted path) and the allowed range.
    """
    if isinstance(doc, dict) and not doc:
        raise ConfigError("<root>", f"the run document is empty; give at least its kind, one of: {', '.join(RUN_KINDS)}")
    if not isinstance(doc, dict):
        raise ConfigError("<root>", f'a run document is a JSON object {{"kind": ...}}, not {type(doc).__name__}')
    if "kind" not in doc:
        raise ConfigError("kind", f"missing; allowed: {', '.join(RUN_KINDS)}")
    try:
        text = json.dumps(doc, default=_json_scalar)
    except (TypeError, ValueError) as exc:
        raise ConfigError("<root>", f"not a JSON document: {exc}") from exc
    try:
        config = _adapter.validate_json(text, strict=True)
    except pydantic.ValidationError as exc:
        raise config_error_from_pydantic(doc, exc) from exc
    check_run_limits(config, max_duration_s=max_duration_s)
    return config


def _check_steps_within(config: BenchConfig) -> None:
    """A throttle or load step after the run's end would never act: refuse it, naming the step and the duration."""
    profiles: list[tuple[str, Any]] = [("throttle.steps", config.throttle), ("dyno.load.steps", config.dyno.load)]
    for path, profile in profiles:
        for k, (time_s, _) in (
            enumerate(getattr(profile, "steps", None) or []) if getattr(profile, "type", None) == "steps" else []
        ):
            if time_s > config.duration_s:
                raise ConfigError(
                    f"{path}.{k}",
                    f"the step at {time_s:g} s is after the run's end (duration_s = {config.duration_s:g} s); "
                    "give a time within the run or a longer duration_s",
                )


def check_run_limits(config: AnyRunConfig, *, max_duration_s: float = DEFAULT_MAX_DURATION_S) -> None:
    """Checks that depend on settings rather than on the schema (the run-length cap)."""
    if isinstance(config, IdentificationConfig):
        name, value = "excitation.duration_s", config.excitation.duration_s * (1 + len(config.validation))
    elif isinstance(config, LiveConfig):  # and SequenceConfig
        name, value = "max_duration_s", config.max_duration_s
    elif isinstance(config, BenchConfig | CruiseConfig):
        name, value = "duration_s", config.duration_s
        if isinstance(config, BenchConfig):
            _check_steps_within(config)
    elif isinstance(config, SweepConfig):
        from engine_core.sweep import expand_sweep

        expand_sweep(config, max_duration_s=max_duration_s)  # every member is a valid run of the base kind
        return
    elif isinstance(config, ValidationConfig):
        from engine_core.control.validation import PRE_ROLL_S, SEQUENCES

        last = [SEQUENCES[s][-1][0] for s in config.sequences] + (
            [max(t for t, _ in config.user_steps) + 4.0] if config.user_steps else []
        )
        name, value = "user_steps" if config.user_steps else "sequences", sum(PRE_ROLL_S + t for t in last)
    else:
        return
    if value > max_duration_s:
        raise ConfigError(name, f"{value:g} s exceeds the maximum run duration of {max_duration_s:g} s")
