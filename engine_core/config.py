"""Run configurations: one JSON document per run, ``{"kind": ..., ...}``.

The same document is what the CLI runs, what the REST API accepts and what the run
history stores.  Each kind is a pydantic model whose ``Field`` bounds encode the
physical envelope; :func:`parse_run_config` turns any validation failure into a
:class:`~engine_core.errors.ConfigError` that names the field and the allowed range.
"""

from __future__ import annotations

import re
from typing import Annotated, Any, Literal

import pydantic
from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from engine_core.errors import ConfigError
from engine_core.plant import params as P

#: Nyquist frequency of the fixed 1 kHz control rate [Hz].
NYQUIST_HZ = 500.0
#: Default upper bound of a run's simulated duration [s]; the server makes it a setting.
DEFAULT_MAX_DURATION_S = 600.0

ThrottleDeg = Annotated[float, Field(ge=0.0, le=90.0, description="throttle plate angle [deg], 0-90")]
SpeedRpm = Annotated[float, Field(ge=0.0, le=8000.0, description="shaft speed [rpm], 0-8000")]
TimeS = Annotated[float, Field(ge=0.0, le=86_400.0, description="time from run start [s]")]
TorqueNm = Annotated[float, Field(ge=-300.0, le=300.0, description="torque [Nm], -300..300")]
FrequencyHz = Annotated[float, Field(gt=0.0, lt=NYQUIST_HZ, description="frequency [Hz], 0 < f < 500 (the 1 kHz Nyquist)")]


class Strict(BaseModel):
    """Base of every config model: unknown fields and NaN/inf are rejected."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


# --- throttle signals ---------------------------------------------------------------
class ConstantThrottle(Strict):
    type: Literal["constant"] = "constant"
    value_deg: ThrottleDeg = 5.0


class StepsThrottle(Strict):
    type: Literal["steps"]
    initial_deg: ThrottleDeg = 5.0
    steps: list[tuple[TimeS, ThrottleDeg]] = Field(default_factory=list, max_length=10_000)


class RampThrottle(Strict):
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
    offset_deg: ThrottleDeg = 5.0
    amplitude_deg: Annotated[float, Field(ge=0.0, le=45.0, description="excitation amplitude [deg], 0-45")] = 1.0
    start_s: TimeS = 0.0

    @model_validator(mode="after")
    def _within_plate_range(self) -> ExcitationBase:
        lo, hi = self.offset_deg - self.amplitude_deg, self.offset_deg + self.amplitude_deg
        if lo < 0.0 or hi > 90.0:
            raise ValueError(
                f"offset_deg ± amplitude_deg spans {lo:g}..{hi:g} deg; it must stay within 0-90 deg"
            )
        return self


class ChirpThrottle(ExcitationBase):
    """The paper's chirp (Eq. 18) added to a throttle offset."""

    type: Literal["chirp"]
    start_hz: FrequencyHz = 0.1
    end_hz: FrequencyHz = 10.0
    duration_s: Annotated[float, Field(gt=0.0, le=3600.0)] = 20.0


class MultisineThrottle(ExcitationBase):
    type: Literal["multisine"]
    min_hz: FrequencyHz = 0.1
    max_hz: FrequencyHz = 10.0
    n_tones: Annotated[int, Field(ge=1, le=200)] = 20
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0


class PrbsThrottle(ExcitationBase):
    type: Literal["prbs"]
    bit_time_s: Annotated[float, Field(ge=0.002, le=60.0, description="bit length [s], >= 2 samples")] = 0.05
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0


class TableThrottle(Strict):
    type: Literal["table"]
    points: list[tuple[TimeS, ThrottleDeg]] = Field(min_length=1, max_length=100_000)


ThrottleSignal = Annotated[
    ConstantThrottle | StepsThrottle | RampThrottle | ChirpThrottle | MultisineThrottle | PrbsThrottle | TableThrottle,
    Field(discriminator="type"),
]


# --- dyno load profiles (torque mode) -------------------------------------------------
class ConstantLoad(Strict):
    type: Literal["constant"] = "constant"
    torque_nm: TorqueNm = 0.0


class RampLoad(Strict):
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
    type: Literal["steps"]
    initial_nm: TorqueNm = 10.0
    steps: list[tuple[TimeS, TorqueNm]] = Field(default_factory=list, max_length=10_000)


class SineLoad(Strict):
    type: Literal["sine"]
    offset_nm: TorqueNm = 40.0
    amplitude_nm: Annotated[float, Field(ge=0.0, le=150.0)] = 10.0
    frequency_hz: FrequencyHz = 0.2
    start_s: TimeS = 0.0


class TableLoad(Strict):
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
    speed_noise_rpm: Annotated[float, Field(ge=0.0, le=100.0)] = 0.0
    speed_quantization_rpm: Annotated[float, Field(ge=0.0, le=100.0)] = 0.0
    flange_noise_nm: Annotated[float, Field(ge=0.0, le=100.0)] = 0.0
    flange_cutoff_hz: FrequencyHz = 200.0
    flange_engine_inertia_kgm2: Annotated[float, Field(ge=0.0, le=10.0)] = 0.0


class LimitsConfig(Strict):
    overspeed_warning_rpm: Annotated[float, Field(gt=0.0, le=10_000.0)] = 5500.0
    overspeed_trip_rpm: Annotated[float, Field(gt=0.0, le=10_000.0)] = 6000.0

    @model_validator(mode="after")
    def _staged(self) -> LimitsConfig:
        if self.overspeed_warning_rpm >= self.overspeed_trip_rpm:
            raise ValueError("overspeed_warning_rpm must be below overspeed_trip_rpm")
        return self


class DynoParamsConfig(Strict):
    torque_constant_nm_per_a: Annotated[float, Field(gt=0.0, le=10.0)] = P.DynoParams.torque_constant_nm_per_a
    back_emf_constant_v_per_rad_s: Annotated[float, Field(gt=0.0, le=10.0)] = P.DynoParams.back_emf_constant_v_per_rad_s
    armature_resistance_ohm: Annotated[float, Field(gt=0.0, le=100.0)] = P.DynoParams.armature_resistance_ohm
    armature_inductance_h: Annotated[float, Field(gt=0.0, le=1.0)] = P.DynoParams.armature_inductance_h
    bus_voltage_v: Annotated[float, Field(gt=0.0, le=1000.0)] = P.DynoParams.bus_voltage_v
    current_limit_a: Annotated[float, Field(gt=0.0, le=5000.0)] = P.DynoParams.current_limit_a


class ShaftParamsConfig(Strict):
    inertia_kgm2: Annotated[float, Field(gt=0.0, le=100.0)] = P.ShaftParams.inertia_kgm2
    friction_nms_per_rad: Annotated[float, Field(gt=0.0, le=10.0)] = P.ShaftParams.friction_nms_per_rad


class ControllerParamsConfig(Strict):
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


class PlantConfig(Strict):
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


class RunBase(Strict):
    label: Annotated[str, Field(max_length=200)] = ""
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

    @model_validator(mode="after")
    def _interactive(self) -> LiveConfig:
        if self.dyno.events:
            raise ValueError("dyno.events are for batch runs; a live session is commanded over REST")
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


ControllerKind = Literal["fixed_pid", "gain_scheduled", "gain_scheduled_dob", "gain_scheduled_dob_measured"]
#: The paper's load ramps (§6): 10 -> 70 Nm and 70 -> 10 Nm in 10 s, after 2 s at the start load.
PAPER_RAMP_UP = RampLoad(type="ramp", start_nm=10.0, end_nm=70.0, start_s=2.0, end_s=12.0)
PAPER_RAMP_DOWN = RampLoad(type="ramp", start_nm=70.0, end_nm=10.0, start_s=2.0, end_s=12.0)


class CruiseDesignConfig(Strict):
    """How the cruise controllers are designed: scheduling points, robustness bound, DOB."""

    speed_rpm: Annotated[float, Field(ge=800.0, le=3500.0)] = 2000.0
    schedule_throttle_deg: list[Annotated[float, Field(ge=1.0, le=30.0)]] = Field(default=[3.0, 5.0, 10.0], min_length=1, max_length=6)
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

    @model_validator(mode="after")
    def _points(self) -> CruiseDesignConfig:
        if any(b <= a for a, b in zip(self.schedule_throttle_deg, self.schedule_throttle_deg[1:], strict=False)):
            raise ValueError("schedule_throttle_deg must increase strictly")
        return self


class CruiseConfig(RunBase, CruiseDesignConfig):
    """Cruise control (paper §6-7): dyno in torque mode applies the load, throttle holds the speed."""

    kind: Literal["cruise"] = "cruise"
    duration_s: Annotated[float, Field(gt=0.0, le=600.0)] = 30.0
    load: LoadProfile = Field(default_factory=lambda: PAPER_RAMP_UP)
    controllers: list[ControllerKind] = Field(default=["fixed_pid", "gain_scheduled", "gain_scheduled_dob"], min_length=1, max_length=4)
    band_rpm: Annotated[float, Field(gt=0.0, le=500.0, description="recovery band around the reference [rpm]")] = 5.0
    model_ids: list[Annotated[str, Field(max_length=64)]] = Field(
        default_factory=list, max_length=14,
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
            raise ValueError(f"load reaches {np.max(np.abs(torque)):.1f} Nm; the dyno's envelope is ±{limit:.1f} Nm (Kt x current limit)")
        return load


class ValidationConfig(RunBase):
    """Closed-loop validation (paper §5, Fig. 15): a torque PI drives the throttle."""

    kind: Literal["validation"] = "validation"
    speed_rpm: Annotated[float, Field(ge=800.0, le=3500.0)] = 2000.0
    throttle_deg: Annotated[float, Field(ge=1.0, le=30.0, description="operating point the models are identified at")] = 5.0
    methods: list[Literal["ss", "narx", "hw"]] = Field(default=["ss", "narx", "hw"], min_length=1, max_length=3)
    sequences: list[Literal["full_range", "60_74_nm", "63_64_nm"]] = Field(default=["full_range", "60_74_nm", "63_64_nm"], max_length=3)
    user_steps: list[tuple[TimeS, Annotated[float, Field(ge=0.0, le=200.0)]]] = Field(default_factory=list, max_length=1000)
    model_ids: list[Annotated[str, Field(max_length=64)]] = Field(
        default_factory=list, max_length=3, description="stored models (GET /api/models) to validate instead of identifying new ones"
    )
    models: list[dict[str, Any]] = Field(
        default_factory=list, max_length=3, description="embedded model documents; the server fills these from model_ids"
    )
    kp_deg_per_nm: Annotated[float, Field(ge=0.0, le=10.0)] = 0.01
    ki_deg_per_nm_s: Annotated[float, Field(gt=0.0, le=100.0)] = 0.5
    plant: PlantConfig = Field(default_factory=PlantConfig)
    noise: NoiseConfig = Field(default_factory=NoiseConfig)

    @model_validator(mode="after")
    def _something_to_run(self) -> ValidationConfig:
        if not self.sequences and not self.user_steps:
            raise ValueError("user_steps are needed when sequences is empty: nothing to validate")
        return self


class PaperConfig(RunBase, CruiseDesignConfig):
    """The paper's whole pipeline with its settings, in one run."""

    kind: Literal["paper"] = "paper"


RunConfig = Annotated[
    BenchConfig | LiveConfig | IdentificationConfig | ValidationConfig | CruiseConfig | PaperConfig,
    Field(discriminator="kind"),
]
AnyRunConfig = BenchConfig | LiveConfig | IdentificationConfig | ValidationConfig | CruiseConfig | PaperConfig
RUN_KINDS: tuple[str, ...] = ("bench", "live", "identification", "validation", "cruise", "paper")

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
    return ConfigError(path or "<root>", msg)


def parse_run_config(doc: Any, *, max_duration_s: float = DEFAULT_MAX_DURATION_S) -> AnyRunConfig:
    """Validate a run document and return its typed config.

    Raises
    ------
    ConfigError
        Naming the first offending field (dotted path) and the allowed range.
    """
    if isinstance(doc, dict) and "kind" not in doc:
        raise ConfigError("kind", f"missing; allowed: {', '.join(RUN_KINDS)}")
    try:
        config = _adapter.validate_python(doc)
    except pydantic.ValidationError as exc:
        raise config_error_from_pydantic(doc, exc) from exc
    check_run_limits(config, max_duration_s=max_duration_s)
    return config


def check_run_limits(config: AnyRunConfig, *, max_duration_s: float = DEFAULT_MAX_DURATION_S) -> None:
    """Checks that depend on settings rather than on the schema (the run-length cap)."""
    if isinstance(config, IdentificationConfig):
        name, value = "excitation.duration_s", config.excitation.duration_s * (1 + len(config.validation))
    elif isinstance(config, LiveConfig):
        name, value = "max_duration_s", config.max_duration_s
    elif isinstance(config, BenchConfig | CruiseConfig):
        name, value = "duration_s", config.duration_s
    elif isinstance(config, ValidationConfig):
        from engine_core.control.validation import PRE_ROLL_S, SEQUENCES

        last = [SEQUENCES[s][-1][0] for s in config.sequences] + ([max(t for t, _ in config.user_steps) + 4.0] if config.user_steps else [])
        name, value = "user_steps" if config.user_steps else "sequences", sum(PRE_ROLL_S + t for t in last)
    else:
        return
    if value > max_duration_s:
        raise ConfigError(name, f"{value:g} s exceeds the maximum run duration of {max_duration_s:g} s")
