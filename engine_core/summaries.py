"""Typed summaries of runs: what each run kind reports besides its signals.

These models are the contract between the numerics, the stored history, the REST API
(published in OpenAPI) and the web UI, which reads them by these field names.  Counts are
integers, everything else carries its unit in its name.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from engine_core.units import CONTROL_PERIOD_S

#: The window of the "last 1 s" means [s].
LAST_WINDOW_S = 1.0


class BenchSummary(BaseModel):
    """Summary of a bench run or a live session; speed and torque fields are absent for an empty record."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    n_samples: int = Field(ge=0, description="samples recorded (1 kHz)")
    duration_s: float = Field(ge=0.0, description="simulated time recorded [s]")
    final_speed_rpm: float | None = None
    max_speed_rpm: float | None = None
    min_speed_rpm: float | None = None
    max_abs_speed_error_rpm: float | None = None
    mean_engine_torque_last_1s_nm: float | None = None
    mean_dyno_torque_last_1s_nm: float | None = None
    max_engine_torque_nm: float | None = None
    trip_time_s: float | None = Field(default=None, description="time of the overspeed trip [s], if the run tripped")


def summarize_channels(channels: dict[str, np.ndarray], *, trip_time_s: float | None = None) -> BenchSummary:
    """The :class:`BenchSummary` of named 1 kHz channels (the plant layout's names)."""
    n = len(channels["time_s"])
    if not n:
        return BenchSummary(n_samples=0, duration_s=0.0, trip_time_s=trip_time_s)
    last = slice(max(0, n - round(LAST_WINDOW_S / CONTROL_PERIOD_S)), n)
    speed = channels["speed_rpm"]
    return BenchSummary(
        n_samples=n,
        duration_s=n * CONTROL_PERIOD_S,
        final_speed_rpm=float(speed[-1]),
        max_speed_rpm=float(speed.max()),
        min_speed_rpm=float(speed.min()),
        max_abs_speed_error_rpm=float(np.abs(channels["speed_error_rpm"]).max()),
        mean_engine_torque_last_1s_nm=float(channels["engine_torque_nm"][last].mean()),
        mean_dyno_torque_last_1s_nm=float(channels["dyno_torque_nm"][last].mean()),
        max_engine_torque_nm=float(channels["engine_torque_nm"].max()),
        trip_time_s=trip_time_s,
    )


class _Doc(BaseModel):
    """A typed part of a stored summary.

    Unknown keys are refused, so a drift between the numerics and this contract fails where
    the summary is written.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)


class BodeData(_Doc):
    """A model's frequency response up to its Nyquist frequency."""

    frequency_hz: list[float]
    magnitude_db: list[float]
    phase_deg: list[float]


class BodeConfidence(_Doc):
    """Percentile band of the Bode plot and the pole cloud from parameter draws."""

    frequency_hz: list[float]
    level: float = Field(description="the band's probability (0.99 is the 99 % band)")
    magnitude_db_low: list[float]
    magnitude_db_high: list[float]
    phase_deg_low: list[float]
    phase_deg_high: list[float]
    pole_draws: list[list[float]] = Field(description="[re, im] of every draw's poles")


class ParameterEstimate(_Doc):
    """One estimated coefficient with its standard deviation."""

    name: str
    value: float
    std: float


class ParameterUncertainty(_Doc):
    """Parameter covariance of a linear model."""

    parameters: list[ParameterEstimate]
    covariance: list[list[float]]
    noise_std: float


class EmpiricalFrf(_Doc):
    """H1 spectral estimate of the frequency response, with coherence and the excited band."""

    frequency_hz: list[float]
    magnitude_db: list[float]
    phase_deg: list[float]
    coherence: list[float]
    excited_band_hz: list[float]


class OrderScoreDoc(_Doc):
    """One candidate order of an order selection."""

    order: int
    n_parameters: int
    fit_percent_validation: float
    aic: float
    fpe: float


class OrderSelectionDoc(_Doc):
    """Scores of every candidate order and the suggested one."""

    scores: list[OrderScoreDoc]
    suggested_order: int
    rule: str


class Residuals(_Doc):
    """Residual whiteness and independence checks (MATLAB's ``resid``)."""

    autocorrelation: list[float]
    input_cross_correlation: list[float]
    band: float = Field(description="the 99 % confidence band of both correlations")


class IdentificationOperatingPoint(_Doc):
    """Where a simulated identification ran: the dyno's speed, the throttle and the torque there."""

    speed_rpm: float
    throttle_deg: float
    torque_nm: float


class Reconstruction(_Doc):
    """How well Eq. 17 rebuilt the engine torque from the speed error (after the excitation starts)."""

    filtered_rms_nm: float
    filtered_fit_percent: float
    raw_rms_nm: float
    raw_fit_percent: float


class TorqueFilter(_Doc):
    """The low-pass filter of the torque reconstruction."""

    order: int
    cutoff_hz: float


class MethodFit(_Doc):
    """One fitted structure of a simulated identification."""

    fit_percent_estimation: float
    fit_percent_chirp: float | None = Field(default=None, description="fit on the held-out chirp record [%]")
    fit_percent_steps: float | None = Field(default=None, description="fit on the held-out step record [%]")
    elapsed_s: float
    converged: bool
    warnings: list[str]
    input_delay_samples: int | None
    input_delay_s: float | None
    residuals: Residuals
    bode: BodeData | None
    zeros: list[list[float]] | None = None
    poles: list[list[float]] | None = None
    minimum_phase: bool | None = None


class IdentificationSummary(_Doc):
    """Summary of an ``identification`` run (paper §4): the experiment and every fitted model."""

    operating_point: IdentificationOperatingPoint
    amplitude_deg: float = Field(description="chirp amplitude on the throttle [deg]")
    settle_time_s: float
    reconstruction: Reconstruction
    filter: TorqueFilter
    decimate_to_hz: float | None
    methods: dict[str, MethodFit]
    held_out_traces: dict[str, dict[str, list[float]]] = Field(
        default_factory=dict, description="per held-out record: time_s, measured_nm and each model's simulation [Nm]"
    )
    elapsed_s: float | None = None


class DatasetOperatingPoint(_Doc):
    """The offsets removed from a dataset's input and output, in their own units."""

    u: float
    y: float
    u_unit: str
    y_unit: str


class DatasetMethodFit(_Doc):
    """One fitted structure of a dataset identification."""

    fit_percent_estimation: float
    fit_percent_validation: float
    elapsed_s: float
    warnings: list[str]
    input_delay_samples: int | None
    order: int | None
    refinement_start: str | None
    bode: BodeData | None
    uncertainty: ParameterUncertainty | None = None
    bode_confidence: BodeConfidence | None = None
    zeros: list[list[float]] | None = None
    poles: list[list[float]] | None = None


class DatasetIdentificationSummary(_Doc):
    """Summary of a ``dataset_identification`` run: preprocessing, delay, FRF and every fitted model."""

    dataset_id: str
    preprocessing: list[str] = Field(description="each preprocessing step, in order")
    rate_change: str | None = Field(description="the rate change made before fitting, if any")
    model_rate_hz: float
    native_rate_hz: float
    operating_point: DatasetOperatingPoint
    input_delay_samples: int
    input_delay_s: float
    delay_source: str
    empirical_frf: EmpiricalFrf
    methods: dict[str, DatasetMethodFit]
    order_selection: dict[str, OrderSelectionDoc] | None = None
    elapsed_s: float | None = None


class LoopRmse(_Doc):
    """One model's torque-loop validation on one sequence (paper Tables 5-7)."""

    rmse_nm: float
    diverged: bool
    oscillating: bool


class TorquePi(_Doc):
    """The torque PI of the validation loops and where its gains came from."""

    kp_deg_per_nm: float
    ki_deg_per_nm_s: float
    source: str
    ms: float | None
    ms_max: float | None
    control_dt_s: float


class ValidationSummary(_Doc):
    """Summary of a ``validation`` run (paper §5, Fig. 15)."""

    rmse: dict[str, dict[str, LoopRmse]] = Field(description="sequence -> model type -> loop RMSE")
    pi: TorquePi
    sequences: dict[str, list[list[float]]] = Field(description="sequence -> [time_s, torque reference Nm] points")
    pre_roll_s: float
    identification: dict[str, MethodFit]
    model_ids: list[str]
    operating_throttle_deg: float
    comparison_notes: dict[str, str]


class ControllerMetrics(_Doc):
    """One controller's cruise figures under one load (paper Tables 8-9), with its Ms beside them."""

    max_deviation_rpm: float
    rmse_rpm: float
    rmse_window_s: list[float] = Field(description="[start, end] of the RMSE window [s]")
    recovery_time_s: float | None = Field(description="last exit from the band after the load settled [s]; None if never back")
    recovery_from_s: float
    recovered: bool
    band_rpm: float
    min_dwell_s: float
    peak_throttle_deg: float
    max_throttle_rate_deg_per_s: float = Field(
        description="peak |d throttle / dt| of the command [deg/s], unrounded (shown to 3 significant digits)"
    )
    rate_limited_fraction: float | None = Field(
        default=None, description="share of control steps the command moved at its rate limit (None: stored before it was kept)"
    )
    saturation_time_s: float
    status: str
    ms: float | None = Field(
        default=None,
        description="worst Ms at the scheduling points; null: a checked loop is unstable (Ms unbounded) or not checked",
    )
    ms_between_points: float | None = Field(
        default=None,
        description="worst Ms of the interpolated controller between points; null: a checked loop is unstable (Ms unbounded) (unstable_loops_between_points "
        "counts them) or there is one point",
    )
    unstable_loops: int = Field(default=0, description="checked loops at the scheduling points that are unstable (ms is None)")
    unstable_loops_between_points: int = Field(
        default=0, description="checked loops between the points that are unstable (ms_between_points is None)"
    )


class RobustnessMetrics(_Doc):
    """One controller's figures in one robustness scenario."""

    max_deviation_rpm: float
    rmse_rpm: float
    recovery_time_s: float | None
    recovered: bool
    max_throttle_rate_deg_per_s: float
    rate_limited_fraction: float | None = Field(default=None, description="share of control steps at the rate limit")
    status: str


class RobustnessScenario(_Doc):
    """One perturbation of the plant or the test, and every controller's figures in it."""

    description: str
    controllers: dict[str, RobustnessMetrics]


class RobustnessStudy(_Doc):
    """The robustness table: scenarios x controllers."""

    duration_s: float
    controllers: list[str]
    scenarios: dict[str, RobustnessScenario]
    controller_ms: dict[str, float | None] = Field(
        description="each controller's Ms at the scheduling points; null: a checked loop is unstable (Ms unbounded)"
    )
    controller_ms_between_points: dict[str, float | None] | None = Field(
        default=None,
        description="each controller's worst Ms between the points, a value null: a checked loop is unstable (Ms unbounded); the whole field null: one point, "
        "or stored before it was kept",
    )
    notes: list[str] = Field(default_factory=list, description="one sentence per row the table alone would mislead on")


class PIDGainsDoc(_Doc):
    """PID gains on an error in rpm, output in throttle degrees."""

    kp_deg_per_rpm: float
    ki_deg_per_rpm_s: float
    kd_deg_s_per_rpm: float
    derivative_filter_s: float


class LoopReportDoc(_Doc):
    """Margins, Ms and closed-loop poles of one speed loop."""

    ms: float | None = Field(description="sensitivity peak; null when the closed loop is unstable (Ms unbounded)")
    gain_margin: float
    phase_margin_deg: float
    crossover_rad_s: float
    closed_loop_poles: list[list[float]]
    stable: bool
    pole_domain: str


class GateCheck(_Doc):
    """The model quality gate's verdict on one model of a scheduling point."""

    fit_percent: float | None
    fit_record: str
    fit_floor_percent: float
    slowest_pole: list[float] | None
    pole_domain: str
    passed: bool


class DesignPoint(_Doc):
    """One scheduling point of the cruise design."""

    throttle_deg: float
    model_source: str
    model_ids: list[str]
    gains: PIDGainsDoc
    loop: LoopReportDoc
    ss_fit_percent_steps: float | None
    tf_fit_percent_steps: float | None
    ss_zeros: list[list[float]] | None
    ms_with_dob_single: float | None
    ms_with_dob_scheduled: float | None
    ms_with_dob: float | None
    dob_stable: bool | None
    dob_flagged: bool | None
    matched_gains: PIDGainsDoc | None
    matched_ms: float | None
    effective_damping_nms_per_rad: float | None
    hand_edited: bool
    gate: dict[str, GateCheck] | None
    loop_bode: dict[str, BodeData] | None


class FixedPidDesign(_Doc):
    """The fixed PID: the one point it is tuned at, its gains and loop."""

    throttle_deg: float
    gains: PIDGainsDoc
    loop: LoopReportDoc


class CombinedCheck(_Doc):
    """Ms and stability of PID + observer at one controller throttle on one point's model."""

    throttle_deg: float
    model_throttle_deg: float
    ms: float | None = Field(description="sensitivity peak; null when the closed loop is unstable (Ms unbounded)")
    stable: bool
    largest_pole_abs: float
    on_grid: bool
    flagged: bool


class PolesZeros(_Doc):
    """A transfer function's order as pole and zero counts."""

    poles: int
    zeros: int


class ObserverDoc(_Doc):
    """One disturbance observer design (paper §7)."""

    kind: str
    q_order: int
    q_cutoff_hz: float
    required_order: int
    dropped_zeros: list[list[float]]
    delay_s: float
    model_order: PolesZeros
    identified_order: PolesZeros


class DesignTimings(_Doc):
    """Where the cruise design spent its time [s]."""

    identification_s: float
    tuning_s: float
    checks_s: float
    total_s: float


class CruiseDesignSummary(_Doc):
    """The gain-scheduled design: points, the fixed PID, observers and the combined-loop checks."""

    points: list[DesignPoint]
    fixed_pid: FixedPidDesign
    ms_max: float
    combined_ms_max: float
    controller_ms: dict[str, float | None] = Field(
        description="each controller's worst Ms at the points; null: a checked loop is unstable (Ms unbounded). The measured-load DOB is feed-forward of the "
        "measured torque, so its loop is the GS PID's and so is its Ms"
    )
    controller_ms_between_points: dict[str, float | None] | None = Field(
        description="the same between the points; the whole field null for one point"
    )
    checks: dict[str, list[CombinedCheck]]
    flagged: list[str]
    off_grid_rule: str
    dob: dict[str, list[ObserverDoc]]
    elapsed_s: DesignTimings


#: What a study's ``warnings`` list holds (the run's ``reason`` carries their headline).
WARNINGS_DESCRIPTION = (
    "one line per controller kind this run drove whose checked loops (at or between the scheduling points) "
    "exceed the stated Ms bound or are unstable; the run still succeeded, its reason starts with "
    "'succeeded with warnings' and the run list marks it (has_warnings)"
)


class CruiseSummary(_Doc):
    """Summary of a ``cruise`` run (paper §6-7): the design and each controller's figures."""

    design: CruiseDesignSummary
    metrics: dict[str, ControllerMetrics]
    speed_rpm: float
    model_ids: list[str]
    comparison_notes: dict[str, str]
    robustness: RobustnessStudy | None = None
    warnings: list[str] = Field(default_factory=list, description=WARNINGS_DESCRIPTION)


class PaperOperatingPoint(_Doc):
    """Where each stage of the paper run ran."""

    speed_rpm: float
    identification_throttle_deg: float
    validation_throttle_deg: float
    schedule_throttle_deg: list[float]
    paper_speed_rpm: float


class PaperFit(_Doc):
    """One structure's fits in the paper run's table."""

    fit_percent: float | None = Field(description="held-out chirp fit [%]")
    fit_percent_steps: float | None
    fit_percent_estimation: float


class PaperSummary(_Doc):
    """Summary of a ``paper`` run: every stage at one operating point, beside the paper's figures."""

    operating_point: PaperOperatingPoint
    identification: dict[str, PaperFit]
    identification_detail: IdentificationSummary
    validation: dict[str, dict[str, LoopRmse]]
    validation_pi: TorquePi
    cruise: dict[str, dict[str, ControllerMetrics]] = Field(description="load -> controller -> figures")
    robustness: RobustnessStudy
    design: CruiseDesignSummary
    paper: dict[str, Any] = Field(description="the paper's own figures (engine_core.paper.PAPER_FIGURES)")
    comparison_notes: dict[str, str]
    timings_s: dict[str, float] = Field(description="wall time per stage [s]")
    cpu_s: dict[str, float] = Field(description="CPU time of the process (all threads) per stage [s]")
    elapsed_s: float
    cpu_total_s: float = Field(description="CPU time of the whole run [s]")
    warnings: list[str] = Field(default_factory=list, description=WARNINGS_DESCRIPTION)


class MetricStats(_Doc):
    """Min, mean and max of one metric over a sweep's finished members."""

    min: float
    mean: float
    max: float


class SweepMemberRow(_Doc):
    """One member of a sweep: its varied inputs, how it ended and its key metrics."""

    index: int
    inputs: dict[str, Any]
    status: str
    reason: str
    metrics: dict[str, float]


class SweepSummary(_Doc):
    """Summary of a ``sweep`` run: counts by status and per-metric statistics over its members."""

    n_members: int
    n_done: int
    by_status: dict[str, int]
    design: Literal["grid", "monte_carlo"]
    fields: list[str] = Field(description="the varied fields (dotted paths of the base run document)")
    base_kind: str | None
    metric_stats: dict[str, MetricStats]
    executor: str | None = Field(default=None, description="where the members ran (local pool or Dask)")
    wall_s: float | None = None
    members_per_s: float | None = None
    members: list[SweepMemberRow] | None = Field(
        default=None, description="the members' table (a sweep run by the CLI; the server lists them at /members)"
    )
