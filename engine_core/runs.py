"""One entry point for every run kind: ``execute(config) -> RunOutcome``.

The CLI and the server's job runner call :func:`execute`; each kind's pipeline lives in
its own module and reports progress, streams signal rows and honours cancellation
through the same three callbacks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel

from engine_core._blas import single_blas_thread
from engine_core.config import (
    AnyRunConfig,
    BenchConfig,
    CruiseConfig,
    DatasetIdentificationConfig,
    IdentificationConfig,
    PaperConfig,
    ReplayConfig,
    SequenceConfig,
    SweepConfig,
    ValidationConfig,
)
from engine_core.errors import ConfigError
from engine_core.plant.layout import CHANNEL_UNITS, CHANNELS
from engine_core.simulation import SimulationResult, simulate_bench
from engine_core.summaries import (
    CruiseSummary,
    DatasetIdentificationSummary,
    IdentificationSummary,
    PaperSummary,
    ValidationSummary,
)

RunStatus = Literal["succeeded", "failed", "cancelled", "tripped"]
#: Called with the newest signal rows as named channels (each 1-D, same length).
ChunkCallback = Callable[[dict[str, np.ndarray]], None]
#: Called with the fraction done (0-1) and a short message.
ProgressCallback = Callable[[float, str], None]
CancelCheck = Callable[[], bool]

_SIM_STATUS: dict[str, RunStatus] = {"succeeded": "succeeded", "tripped": "tripped", "failed": "failed", "cancelled": "cancelled"}


@dataclass(frozen=True)
class RunOutcome:
    """What a run produced: status, signals (1 kHz, named, with units), summary, models."""

    status: RunStatus
    reason: str
    channels: dict[str, np.ndarray]
    units: dict[str, str]
    summary: dict[str, Any] = field(default_factory=dict)
    events: list[dict[str, Any]] = field(default_factory=list)
    models: list[dict[str, Any]] = field(default_factory=list)


#: The start of a succeeded run's reason when its summary carries warnings (a cruise design above its bound).
WARNINGS_REASON_PREFIX = "succeeded with warnings"


def warnings_reason(warnings: list[str]) -> str:
    """The run's status line for a study's ``warnings``: ``""`` when there are none.

    ``"succeeded with warnings (2): GS PID: ...; GS PID + DOB: ..."``; the run list tells such a
    run by :func:`has_warnings` on its status and reason.
    """
    return f"{WARNINGS_REASON_PREFIX} ({len(warnings)}): " + "; ".join(warnings) if warnings else ""


def has_warnings(status: str, reason: str) -> bool:
    """Whether a run with this status and reason succeeded with warnings (see :func:`warnings_reason`)."""
    return status == "succeeded" and reason.startswith(WARNINGS_REASON_PREFIX)


def _typed(model: type[BaseModel], summary: dict[str, Any]) -> dict[str, Any]:
    """``summary`` checked against its published contract ``model``, as stored (JSON-ready)."""
    return model.model_validate(summary).model_dump()


def rows_to_channels(rows: np.ndarray) -> dict[str, np.ndarray]:
    """Sample-major rows ``(n, N_CHANNELS)`` as named 1-D channels."""
    return {name: rows[:, k] for k, (name, _) in enumerate(CHANNELS)}


def block_to_channels(block: np.ndarray) -> dict[str, np.ndarray]:
    """A channel-major block ``(N_CHANNELS, n)`` as named 1-D channels (views)."""
    return {name: block[k] for k, (name, _) in enumerate(CHANNELS)}


def outcome_from_simulation(result: SimulationResult) -> RunOutcome:
    """A bench simulation result as a run outcome."""
    summary = result.summary.model_dump(exclude_none=True)
    return RunOutcome(
        status=_SIM_STATUS[result.status],
        reason=result.reason,
        channels=result.channels,
        units=result.units,
        summary=summary,
        events=[dict(e) for e in result.events],
    )


@single_blas_thread
def execute(
    config: AnyRunConfig,
    *,
    on_chunk: ChunkCallback | None = None,
    on_progress: ProgressCallback | None = None,
    should_cancel: CancelCheck | None = None,
) -> RunOutcome:
    """Run one validated config of any batch kind to completion (or trip, failure, cancel).

    Raises
    ------
    ConfigError
        For ``kind = "live"``: live sessions are driven by :class:`engine_core.live.LiveSession`.
    """
    if isinstance(config, SweepConfig):
        return _execute_sweep(config, on_progress=on_progress, should_cancel=should_cancel)
    if isinstance(config, IdentificationConfig):
        return _execute_identification(config, on_progress=on_progress, should_cancel=should_cancel)
    if isinstance(config, DatasetIdentificationConfig):
        return _execute_dataset_identification(config, on_progress=on_progress, should_cancel=should_cancel)
    if isinstance(config, ValidationConfig | CruiseConfig | PaperConfig):
        return _execute_study(config, on_progress=on_progress, should_cancel=should_cancel)
    if isinstance(config, SequenceConfig):
        return _execute_sequence(config, on_progress=on_progress, should_cancel=should_cancel)
    if isinstance(config, ReplayConfig):
        return _execute_replay(config)
    if not isinstance(config, BenchConfig):
        raise ConfigError("kind", f"{config.kind!r} runs are interactive; use engine_core.live.LiveSession")

    def chunk(block: np.ndarray, fraction: float) -> None:
        if on_chunk is not None:
            on_chunk(block_to_channels(block))
        if on_progress is not None:
            on_progress(fraction, f"simulated {block[0, -1]:.1f} s")

    return outcome_from_simulation(simulate_bench(config, chunk_s=0.1, on_chunk=chunk, should_cancel=should_cancel))


def _execute_sequence(
    config: SequenceConfig, *, on_progress: ProgressCallback | None = None, should_cancel: CancelCheck | None = None
) -> RunOutcome:
    """A test sequence, unpaced: the stationary-point table is part of the summary."""
    from engine_core.live.sequence import run_sequence
    from engine_core.live.summaries import SequenceSummary

    session, runner = run_sequence(config, progress=on_progress, should_cancel=should_cancel)
    rows = session.rows()
    status: RunStatus = (
        "succeeded"
        if runner.state == "completed"
        else "tripped"
        if session.status == "tripped"
        else "cancelled"
        if session.status == "cancelled"
        else "failed"
    )
    summary = SequenceSummary(
        n_samples=len(rows),
        duration_s=len(rows) * session.bench.dt_s,
        sequence_state=runner.state,
        stationary_points=runner.points,
        skipped_steps=runner.skipped,
        alarms=session.alarms,
        transitions=session.transitions,
    ).model_dump()
    return RunOutcome(
        status,
        session.reason if status in ("tripped", "cancelled") else runner.reason,
        rows_to_channels(rows),
        dict(CHANNEL_UNITS),
        summary,
        list(session.events),
    )


def _execute_replay(config: ReplayConfig) -> RunOutcome:
    """A live session's action log replayed, unpaced, to the original's last sample."""
    from engine_core.live import replay
    from engine_core.live.summaries import ReplaySummary

    session = replay(config, config.action_log, until_step=config.until_step)
    rows = session.rows()[: config.until_step]
    summary = ReplaySummary(
        n_samples=len(rows),
        duration_s=len(rows) * session.bench.dt_s,
        replay_of=config.replay_of,
        alarms=session.alarms,
        transitions=session.transitions,
    ).model_dump()
    return RunOutcome(
        "succeeded",
        f"replayed {len(config.action_log)} logged actions of {config.replay_of or 'a live run'}",
        rows_to_channels(rows),
        dict(CHANNEL_UNITS),
        summary,
        list(session.events),
    )


def _execute_identification(
    config: IdentificationConfig,
    *,
    on_progress: ProgressCallback | None,
    should_cancel: CancelCheck | None,
) -> RunOutcome:
    from engine_core.errors import EngineCoreError
    from engine_core.identification.experiment import run_identification

    try:
        res = run_identification(config, on_progress=on_progress, should_cancel=should_cancel)
    except EngineCoreError as exc:
        return RunOutcome(status="failed", reason=str(exc), channels={}, units={})
    units = {**CHANNEL_UNITS, "torque_reconstructed_nm": "Nm", "torque_true_filtered_nm": "Nm"}
    return RunOutcome(
        status="cancelled" if res["cancelled"] else "succeeded",
        reason="cancelled by request" if res["cancelled"] else "",
        channels=res["channels"],
        units={k: units.get(k, "-") for k in res["channels"]},
        summary={} if res["cancelled"] else _typed(IdentificationSummary, res["summary"]),
        models=[] if res["cancelled"] else res["models"],  # a cancelled run offers no models
    )


def _execute_dataset_identification(
    config: DatasetIdentificationConfig,
    *,
    on_progress: ProgressCallback | None,
    should_cancel: CancelCheck | None,
) -> RunOutcome:
    from engine_core.datasets.identify import run_dataset_identification
    from engine_core.errors import EngineCoreError

    try:
        res = run_dataset_identification(config, on_progress=on_progress, should_cancel=should_cancel)
    except EngineCoreError as exc:
        return RunOutcome(status="failed", reason=str(exc), channels={}, units={})
    return RunOutcome(
        status="cancelled" if res["cancelled"] else "succeeded",
        reason="cancelled by request" if res["cancelled"] else "",
        channels=res["channels"],
        units=res["units"],
        summary={} if res["cancelled"] else _typed(DatasetIdentificationSummary, res["summary"]),
        models=[] if res["cancelled"] else res["models"],
    )


def _execute_study(
    config: ValidationConfig | CruiseConfig | PaperConfig,
    *,
    on_progress: ProgressCallback | None,
    should_cancel: CancelCheck | None,
) -> RunOutcome:
    from engine_core import studies
    from engine_core.errors import EngineCoreError

    study = {"validation": studies.validation_study, "cruise": studies.cruise_study, "paper": studies.paper_study}[config.kind]
    try:
        summary, channels, units, models = study(config, on_progress, should_cancel)  # type: ignore[operator]
    except studies.StudyCancelled as exc:
        return RunOutcome(status="cancelled", reason=f"cancelled by request during: {exc}", channels={}, units={})
    except EngineCoreError as exc:
        return RunOutcome(status="failed", reason=str(exc), channels={}, units={})
    if on_progress is not None:
        on_progress(1.0, "done")
    contract: dict[str, type[BaseModel]] = {"validation": ValidationSummary, "cruise": CruiseSummary, "paper": PaperSummary}
    summary = _typed(contract[config.kind], summary)
    reason = warnings_reason(summary.get("warnings") or [])
    return RunOutcome(status="succeeded", reason=reason, channels=channels, units=units, summary=summary, models=models)


def _execute_sweep(config: SweepConfig, *, on_progress: ProgressCallback | None, should_cancel: CancelCheck | None) -> RunOutcome:
    """Every member in this process, one after another (the server spreads them over its executor)."""
    from engine_core.errors import EngineCoreError
    from engine_core.summaries import SweepMemberRow
    from engine_core.sweep import run_sweep_serially, sweep_summary

    try:
        members, results = run_sweep_serially(
            config, max_duration_s=float("inf"), on_progress=on_progress, should_cancel=should_cancel
        )
    except EngineCoreError as exc:
        return RunOutcome(status="failed", reason=str(exc), channels={}, units={})
    rows = [
        SweepMemberRow(index=r.index, inputs=members[r.index].inputs, status=r.status, reason=r.reason, metrics=r.metrics)
        for r in results
    ]
    summary = sweep_summary(config, results, len(members)).model_copy(update={"members": rows}).model_dump()
    cancelled = len(results) < len(members)
    return RunOutcome(
        status="cancelled" if cancelled else "succeeded",
        reason="cancelled by request" if cancelled else "",
        channels={},
        units={},
        summary=summary,
    )
