"""EngineBench numerics: plant simulator, closed-loop identification and control.

Public API
----------
The names in ``__all__`` are the package's public surface and the only one ``server``
imports (``from engine_core import execute``; a test checks it).  They load on first use,
so importing ``engine_core`` stays cheap: the identification and control stack is imported
only by the code paths that need it.

==========================  =====================================================
run documents               ``parse_run_config``, ``RunConfig``, ``AnyRunConfig``,
                            ``LiveConfig``, ``RUN_KINDS``, ``RunKindName``
running                     ``execute``, ``RunOutcome``, ``rows_to_channels``, ``has_warnings``
live sessions               ``LiveSession``, ``StopKind``, ``IllegalTransitionError``,
                            ``InterlockError``, ``CoastDownPendingError``, ``UnloadInterlock``,
                            ``StagedLimitConfig``, ``RampRatesConfig``, ``DynoMode``,
                            ``EngineMode``, ``EngineTorqueNm``,
                            ``SequenceConfig``, ``SequenceRunner``
summaries                   ``BenchSummary``, ``IdentificationSummary``,
                            ``DatasetIdentificationSummary``, ``ValidationSummary``,
                            ``CruiseSummary``, ``PaperSummary``, ``SweepSummary``, ``LiveSummary``,
                            ``SequenceSummary``, ``ReplaySummary``,
                            ``summarize_channels``
signals and units           ``CHANNELS``, ``CHANNEL_UNITS``, ``CHANNEL_INDEX``, ``unit_from_name``,
                            ``FlagEvents``, ``preview_inputs``, ``InputPreview``
stored models and studies   ``check_stored_models``, ``with_stored_models``,
                            ``paper_table_text``, ``PAPER_FIGURES``
tuner                       ``tune_stored_model``, ``TunerResult``, ``PointGains``,
                            ``ShaftParamsConfig``
sweeps                      ``SweepConfig``, ``SweepMember``, ``SweepMemberResult``,
                            ``expand_sweep``, ``prepare_sweep``, ``run_sweep_members``,
                            ``sweep_batches``, ``sweep_batch_size``, ``sweep_summary``
free text                   ``SingleLineText``, ``MultiLineText`` (no control characters), ``spreadsheet_safe``,
                            ``did_you_mean``
errors                      ``EngineCoreError``, ``ConfigError``
==========================  =====================================================

Array convention
----------------
At the boundaries signals are named 1-D ``numpy.ndarray`` channels sampled on a common
time base (``time_s``).  Inside :mod:`engine_core.identification` multi-channel data is
time-major, shape ``(n_samples, n_channels)``.  Every name carries its unit
(``speed_rpm``, ``throttle_deg``, ``torque_nm``).

numba's compile cache lives in a user cache directory (:mod:`engine_core._cache`), never in
the installed package.

``engine_core`` imports nothing from ``server``, ``fastapi``, ``sqlmodel`` or ``plotly``.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from engine_core._cache import configure_numba_cache

configure_numba_cache()

__version__ = "0.1.0"

#: Public name -> the module that defines it.
_PUBLIC: dict[str, str] = {
    "AnyRunConfig": "engine_core.config",
    "DynoMode": "engine_core.config",
    "EngineMode": "engine_core.config",
    "EngineTorqueNm": "engine_core.config",
    "LiveConfig": "engine_core.config",
    "RUN_KINDS": "engine_core.config",
    "RunKindName": "engine_core.config",
    "RunConfig": "engine_core.config",
    "parse_run_config": "engine_core.config",
    "RunOutcome": "engine_core.runs",
    "execute": "engine_core.runs",
    "has_warnings": "engine_core.runs",
    "rows_to_channels": "engine_core.runs",
    "LiveSession": "engine_core.live",
    "StopKind": "engine_core.live",
    "IllegalTransitionError": "engine_core.live",
    "StateRefusedError": "engine_core.live",
    "CoastDownPendingError": "engine_core.live",
    "InterlockError": "engine_core.live",
    "UnloadInterlock": "engine_core.live",
    "SequenceRunner": "engine_core.live.sequence",
    "SequenceConfig": "engine_core.config",
    "RampRatesConfig": "engine_core.config",
    "StagedLimitConfig": "engine_core.config",
    "CHANNEL_INDEX": "engine_core.plant.layout",
    "BenchSummary": "engine_core.summaries",
    "summarize_channels": "engine_core.summaries",
    "CHANNELS": "engine_core.plant.layout",
    "CHANNEL_UNITS": "engine_core.plant.layout",
    "unit_from_name": "engine_core.units",
    "FlagEvents": "engine_core.simulation",
    "InputPreview": "engine_core.previews",
    "preview_inputs": "engine_core.previews",
    "check_stored_models": "engine_core.stored_models",
    "with_stored_models": "engine_core.stored_models",
    "paper_table_text": "engine_core.paper_report",
    "PointGains": "engine_core.config",
    "ShaftParamsConfig": "engine_core.config",
    "tune_stored_model": "engine_core.control.tuner",
    "TunerResult": "engine_core.control.tuner",
    "PAPER_FIGURES": "engine_core.paper",
    "EngineCoreError": "engine_core.errors",
    "ConfigError": "engine_core.errors",
    "ChannelMapping": "engine_core.datasets.mapping",
    "table_mat_bytes": "engine_core.datasets.export",
    "write_mf4": "engine_core.datasets.export",
    "load_dataset_file": "engine_core.datasets.identify",
    "check_table": "engine_core.datasets.table",
    "check_ranges": "engine_core.datasets.preprocess",
    "Preprocessing": "engine_core.datasets.spec",
    "DatasetError": "engine_core.errors",
    "DatasetTooLarge": "engine_core.errors",
    "Table": "engine_core.datasets.table",
    "extension_of": "engine_core.datasets.readers",
    "read_table": "engine_core.datasets.readers",
    "python_snippet": "engine_core.identification.export",
    "model_from_dict": "engine_core.identification",
    "mat_variables": "engine_core.identification.export",
    "mat_bytes": "engine_core.datasets.export",
    "SweepConfig": "engine_core.config",
    "SweepMember": "engine_core.sweep",
    "SweepMemberResult": "engine_core.sweep",
    "expand_sweep": "engine_core.sweep",
    "prepare_sweep": "engine_core.sweep",
    "run_sweep_members": "engine_core.sweep",
    "sweep_batches": "engine_core.sweep",
    "sweep_batch_size": "engine_core.sweep",
    "sweep_summary": "engine_core.sweep",
    "IdentificationSummary": "engine_core.summaries",
    "DatasetIdentificationSummary": "engine_core.summaries",
    "ValidationSummary": "engine_core.summaries",
    "CruiseSummary": "engine_core.summaries",
    "PaperSummary": "engine_core.summaries",
    "SweepSummary": "engine_core.summaries",
    "LiveSummary": "engine_core.live.summaries",
    "SequenceSummary": "engine_core.live.summaries",
    "ReplaySummary": "engine_core.live.summaries",
    "SingleLineText": "engine_core.text",
    "MultiLineText": "engine_core.text",
    "single_line_text": "engine_core.text",
    "spreadsheet_safe": "engine_core.text",
    "did_you_mean": "engine_core.text",
}

__all__ = [
    "CHANNELS",
    "CHANNEL_INDEX",
    "CHANNEL_UNITS",
    "PAPER_FIGURES",
    "RUN_KINDS",
    "AnyRunConfig",
    "BenchSummary",
    "ChannelMapping",
    "CoastDownPendingError",
    "ConfigError",
    "CruiseSummary",
    "DatasetError",
    "DatasetIdentificationSummary",
    "DatasetTooLarge",
    "DynoMode",
    "EngineCoreError",
    "EngineMode",
    "EngineTorqueNm",
    "FlagEvents",
    "IdentificationSummary",
    "IllegalTransitionError",
    "InputPreview",
    "InterlockError",
    "LiveConfig",
    "LiveSession",
    "LiveSummary",
    "MultiLineText",
    "PaperSummary",
    "PointGains",
    "Preprocessing",
    "RampRatesConfig",
    "ReplaySummary",
    "RunConfig",
    "RunKindName",
    "RunOutcome",
    "SequenceConfig",
    "SequenceRunner",
    "SequenceSummary",
    "ShaftParamsConfig",
    "SingleLineText",
    "StagedLimitConfig",
    "StateRefusedError",
    "StopKind",
    "SweepConfig",
    "SweepMember",
    "SweepMemberResult",
    "SweepSummary",
    "Table",
    "TunerResult",
    "UnloadInterlock",
    "ValidationSummary",
    "__version__",
    "check_ranges",
    "check_stored_models",
    "check_table",
    "did_you_mean",
    "execute",
    "expand_sweep",
    "extension_of",
    "has_warnings",
    "load_dataset_file",
    "mat_bytes",
    "mat_variables",
    "model_from_dict",
    "paper_table_text",
    "parse_run_config",
    "prepare_sweep",
    "preview_inputs",
    "python_snippet",
    "read_table",
    "rows_to_channels",
    "run_sweep_members",
    "single_line_text",
    "spreadsheet_safe",
    "summarize_channels",
    "sweep_batch_size",
    "sweep_batches",
    "sweep_summary",
    "table_mat_bytes",
    "tune_stored_model",
    "unit_from_name",
    "with_stored_models",
    "write_mf4",
]

if TYPE_CHECKING:  # the same names, for type checkers (a test keeps both lists equal)
    from engine_core.config import (
        RUN_KINDS,
        AnyRunConfig,
        DynoMode,
        EngineMode,
        EngineTorqueNm,
        LiveConfig,
        PointGains,
        RampRatesConfig,
        RunConfig,
        RunKindName,
        SequenceConfig,
        ShaftParamsConfig,
        StagedLimitConfig,
        SweepConfig,
        parse_run_config,
    )
    from engine_core.control.tuner import TunerResult, tune_stored_model
    from engine_core.datasets.export import mat_bytes, table_mat_bytes, write_mf4
    from engine_core.datasets.identify import load_dataset_file
    from engine_core.datasets.mapping import ChannelMapping
    from engine_core.datasets.preprocess import check_ranges
    from engine_core.datasets.readers import extension_of, read_table
    from engine_core.datasets.spec import Preprocessing
    from engine_core.datasets.table import Table, check_table
    from engine_core.errors import ConfigError, DatasetError, DatasetTooLarge, EngineCoreError
    from engine_core.identification import model_from_dict
    from engine_core.identification.export import mat_variables, python_snippet
    from engine_core.live import (
        CoastDownPendingError,
        IllegalTransitionError,
        InterlockError,
        LiveSession,
        StateRefusedError,
        StopKind,
        UnloadInterlock,
    )
    from engine_core.live.sequence import SequenceRunner
    from engine_core.live.summaries import LiveSummary, ReplaySummary, SequenceSummary
    from engine_core.paper import PAPER_FIGURES
    from engine_core.paper_report import paper_table_text
    from engine_core.plant.layout import CHANNEL_INDEX, CHANNEL_UNITS, CHANNELS
    from engine_core.previews import InputPreview, preview_inputs
    from engine_core.runs import RunOutcome, execute, has_warnings, rows_to_channels
    from engine_core.simulation import FlagEvents
    from engine_core.stored_models import check_stored_models, with_stored_models
    from engine_core.summaries import (
        BenchSummary,
        CruiseSummary,
        DatasetIdentificationSummary,
        IdentificationSummary,
        PaperSummary,
        SweepSummary,
        ValidationSummary,
        summarize_channels,
    )
    from engine_core.sweep import (
        SweepMember,
        SweepMemberResult,
        expand_sweep,
        prepare_sweep,
        run_sweep_members,
        sweep_batch_size,
        sweep_batches,
        sweep_summary,
    )
    from engine_core.text import MultiLineText, SingleLineText, did_you_mean, single_line_text, spreadsheet_safe
    from engine_core.units import unit_from_name


def __getattr__(name: str) -> Any:
    """Load a public name from its module on first use (PEP 562)."""
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'engine_core' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
