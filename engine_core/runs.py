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

from engine_core.config import AnyRunConfig, BenchConfig, CruiseConfig, IdentificationConfig, PaperConfig, ValidationConfig
from engine_core.errors import ConfigError
from engine_core.plant.layout import CHANNEL_UNITS, CHANNELS
from engine_core.simulation import SimulationResult, simulate_bench

RunStatus = Literal["succeeded", "failed", "cancelled", "tripped"]
#: Called with the newest signal rows as named channels (each 1-D, same length).
ChunkCallback = Callable[[dict[str, np.ndarray]], None]
#: Called with the fraction done (0-1) and a short message.
ProgressCallback = Callable[[float, str], None]
CancelCheck = Callable[[], bool]

_SIM_STATUS: dict[str, RunStatus] = {"ok": "succeeded", "tripped": "tripped", "failed": "failed", "cancelled": "cancelled"}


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


def rows_to_channels(rows: np.ndarray) -> dict[str, np.ndarray]:
    """Sample-major rows ``(n, N_CHANNELS)`` as named 1-D channels."""
    return {name: rows[:, k] for k, (name, _) in enumerate(CHANNELS)}


def block_to_channels(block: np.ndarray) -> dict[str, np.ndarray]:
    """A channel-major block ``(N_CHANNELS, n)`` as named 1-D channels (views)."""
    return {name: block[k] for k, (name, _) in enumerate(CHANNELS)}


def outcome_from_simulation(result: SimulationResult) -> RunOutcome:
    """A bench simulation result as a run outcome."""
    summary: dict[str, Any] = dict(result.summary)
    if result.trip_time_s is not None:
        summary["trip_time_s"] = result.trip_time_s
    return RunOutcome(
        status=_SIM_STATUS[result.status],
        reason=result.reason,
        channels=result.channels,
        units=result.units,
        summary=summary,
        events=[dict(e) for e in result.events],
    )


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
    if isinstance(config, IdentificationConfig):
        return _execute_identification(config, on_progress=on_progress, should_cancel=should_cancel)
    if isinstance(config, ValidationConfig | CruiseConfig | PaperConfig):
        return _execute_study(config, on_progress=on_progress, should_cancel=should_cancel)
    if not isinstance(config, BenchConfig):
        raise ConfigError("kind", f"{config.kind!r} runs are interactive; use engine_core.live.LiveSession")

    def chunk(block: np.ndarray, fraction: float) -> None:
        if on_chunk is not None:
            on_chunk(block_to_channels(block))
        if on_progress is not None:
            on_progress(fraction, f"simulated {block[0, -1]:.1f} s")

    return outcome_from_simulation(simulate_bench(config, chunk_s=0.1, on_chunk=chunk, should_cancel=should_cancel))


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
        summary=res["summary"],
        models=res["models"],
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
    return RunOutcome(status="succeeded", reason="", channels=channels, units=units, summary=summary, models=models)
