"""Sweeps: one base run document run once per member, with some fields varied.

A member is the base document with the varied fields (dotted paths) set: a grid gives the
Cartesian product of value lists, Monte Carlo draws every field from its distribution with
``numpy.random.default_rng(seed)`` (the draws of field ``j`` for member ``i`` depend only on
the seed, the sample count and the field order, so a sweep is reproducible).

Running is split so any executor can distribute it: :func:`prepare_sweep` does the work shared by
all members once (for a cruise base: identify and design the controllers on the base plant),
:func:`run_sweep_members` runs a batch of members on what :func:`prepare_sweep` returned.  A cruise member
runs the controllers designed for the base document against its own plant and noise (a
robustness study, as on a real bench: the controller is tuned on the nominal model); a member
that varies a design field (``ms_max``, ``dob.q_cutoff_hz``, ...) is re-tuned on the base's
identified models.  Every other kind runs through :func:`engine_core.runs.execute`.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from engine_core._blas import single_blas_thread
from engine_core.config import (
    DEFAULT_MAX_DURATION_S,
    CruiseConfig,
    CruiseDesignConfig,
    NormalDistribution,
    SweepConfig,
    parse_run_config,
)
from engine_core.errors import ConfigError, EngineCoreError
from engine_core.summaries import MetricStats, SweepSummary

#: Fields of a cruise document that are not part of its controller design.
_RUN_ONLY_FIELDS = frozenset({"kind", "label", "seed", "duration_s", "load", "controllers", "band_rpm", "model_ids", "models"})
#: Summary entries kept as a member's metrics: numeric leaves at most this deep.
_METRIC_DEPTH = 3
_MAX_METRICS = 64


@dataclass(frozen=True)
class SweepMember:
    """One member: its index, the varied fields' values and its full run document."""

    index: int
    inputs: dict[str, Any]
    doc: dict[str, Any]


@dataclass(frozen=True)
class SweepMemberResult:
    """What one member produced: status, reason, key metrics (dotted names), wall time; signals if kept."""

    index: int
    status: str
    reason: str
    metrics: dict[str, float]
    wall_s: float
    summary: dict[str, Any] = field(default_factory=dict)
    channels: dict[str, np.ndarray] | None = None


@dataclass(frozen=True)
class Prepared:
    """What every member shares: the base config, and for a cruise base its controller design."""

    base: dict[str, Any]
    design: Any = None  # engine_core.control.cruise.CruiseDesign for a cruise base


def set_path(doc: dict[str, Any], path: str, value: Any) -> None:
    """Set ``doc[a][b][c] = value`` for ``path = "a.b.c"``, creating the dicts on the way."""
    node = doc
    *parents, leaf = path.split(".")
    for name in parents:
        child = node.get(name)
        if not isinstance(child, dict):
            child = {}
            node[name] = child
        node = child
    node[leaf] = value


def member_inputs(config: SweepConfig) -> list[dict[str, Any]]:
    """The varied fields' values of every member, in member order."""
    if config.grid:
        names = list(config.grid)
        return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*config.grid.values())]
    mc = config.monte_carlo
    assert mc is not None
    rng = np.random.default_rng(config.seed)
    columns = {}
    for path, dist in mc.distributions.items():
        if isinstance(dist, NormalDistribution):
            columns[path] = rng.normal(dist.mean, dist.std, mc.samples)
        else:
            columns[path] = rng.uniform(dist.low, dist.high, mc.samples)
    return [{p: float(col[i]) for p, col in columns.items()} for i in range(mc.samples)]


def expand_sweep(
    config: SweepConfig, *, max_duration_s: float = DEFAULT_MAX_DURATION_S, validate: bool = True
) -> list[SweepMember]:
    """Every member's document, each validated as a run of the base kind.

    Raises
    ------
    ConfigError
        Naming ``base.<field>`` for a bad base document, ``grid.<path>`` /
        ``monte_carlo.distributions.<path>`` for a varied value the base kind refuses.
    """
    base = dict(config.base)
    if validate:
        _validated(base, "base", max_duration_s)
    members = []
    where = "grid" if config.grid else "monte_carlo.distributions"
    for k, inputs in enumerate(member_inputs(config)):
        doc = copy.deepcopy(base)
        doc.pop("label", None)
        for path, value in inputs.items():
            set_path(doc, path, value)
        if validate:
            try:
                parse_run_config(doc, max_duration_s=max_duration_s)
            except ConfigError as exc:
                f = exc.field
                path = max(inputs, key=lambda p: _shared_depth(p, f))  # the varied field nearest the error
                raise ConfigError(f"{where}.{path}", f"member {k} ({_fmt(inputs)}): {f}: {exc.message}") from exc
        members.append(SweepMember(index=k, inputs=inputs, doc=doc))
    return members


def _shared_depth(a: str, b: str) -> int:
    n = 0
    for x, y in zip(a.split("."), b.split("."), strict=False):
        if x != y:
            break
        n += 1
    return n


def _validated(doc: dict[str, Any], prefix: str, max_duration_s: float) -> Any:
    try:
        return parse_run_config(doc, max_duration_s=max_duration_s)
    except ConfigError as exc:
        raise ConfigError(f"{prefix}.{exc.field}", exc.message) from exc


def _fmt(inputs: dict[str, Any]) -> str:
    return ", ".join(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}" for k, v in inputs.items())


def sweep_batches(members: list[SweepMember], n: int) -> list[list[SweepMember]]:
    """Consecutive batches of at most ``n`` members."""
    return [members[i : i + n] for i in range(0, len(members), n)]


def sweep_batch_size(n_members: int, n_workers: int) -> int:
    """Members per task: about four tasks per worker (load balance) and at most 50 members each."""
    return max(1, min(50, -(-n_members // max(1, 4 * n_workers))))


@single_blas_thread
def prepare_sweep(base: dict[str, Any]) -> Prepared:
    """The work every member shares, done once (for a cruise base: identify and design)."""
    config = parse_run_config(base, max_duration_s=float("inf"))
    if not isinstance(config, CruiseConfig):
        return Prepared(base=base)
    from engine_core.control import design_cruise
    from engine_core.stored_models import stored_scheduling_models

    design = design_cruise(config, seed=config.seed, identified=stored_scheduling_models(config))
    return Prepared(base=base, design=design)


def _design_key(doc: dict[str, Any]) -> str:
    return json.dumps(
        {k: v for k, v in doc.items() if k not in _RUN_ONLY_FIELDS | {"plant", "noise"}}, sort_keys=True, default=str
    )


_redesigns: dict[tuple[int, str], Any] = {}


def _member_design(prepared: Prepared, cfg: CruiseConfig, doc: dict[str, Any]) -> Any:
    """The base design, run on the member's plant and noise; re-tuned if the member changes a design field."""
    from engine_core.control import design_cruise

    design = prepared.design
    design_fields = {k: v for k, v in cfg.model_dump().items() if k in CruiseDesignConfig.model_fields}
    if _design_key(doc) != _design_key(prepared.base):
        key = (id(prepared), _design_key(doc))
        if key not in _redesigns:
            nominal = CruiseDesignConfig(**{**design_fields, "plant": design.config.plant, "noise": design.config.noise})
            identified = {p.throttle_deg: (p.ss_model, p.tf_model, p.identification) for p in design.points}
            _redesigns.clear()  # one prepared sweep at a time per process: keep only its redesigns
            _redesigns[key] = design_cruise(nominal, seed=cfg.seed, identified=identified)
        design = _redesigns[key]
    return dataclasses.replace(design, config=CruiseDesignConfig(**design_fields))


def metrics_of(summary: dict[str, Any]) -> dict[str, float]:
    """A summary's numeric leaves (dotted names, at most three deep; the design details left out)."""
    out: dict[str, float] = {}

    def walk(node: Any, prefix: str, depth: int) -> None:
        if len(out) >= _MAX_METRICS:
            return
        if isinstance(node, bool) or (isinstance(node, int | float) and np.isfinite(node)):
            out[prefix] = float(node)
        elif isinstance(node, dict) and depth < _METRIC_DEPTH:
            for k, v in node.items():
                if k != "design":
                    walk(v, f"{prefix}.{k}" if prefix else str(k), depth + 1)

    walk(summary, "", 0)
    return out


def run_sweep_member(prepared: Prepared, member: SweepMember, *, keep_signals: bool = False) -> SweepMemberResult:
    """Run one member to completion; a bad member is a failed result, never an exception."""
    t0 = time.perf_counter()
    try:
        cfg = parse_run_config(member.doc, max_duration_s=float("inf"))
        if isinstance(cfg, CruiseConfig) and prepared.design is not None:
            from engine_core.control import simulate_cruise

            design = _member_design(prepared, cfg, member.doc)
            per_controller: dict[str, Any] = {}
            channels: dict[str, np.ndarray] = {}
            status = "succeeded"
            for kind in cfg.controllers:
                res, m = simulate_cruise(design, kind, cfg.load, duration_s=cfg.duration_s, seed=cfg.seed, band_rpm=cfg.band_rpm)
                per_controller[kind] = m
                if res.status == "tripped":
                    status = "tripped"
                if keep_signals:
                    channels.setdefault("time_s", res.channels["time_s"])
                    for ch in ("speed_rpm", "throttle_command_deg", "load_torque_nm"):
                        channels[f"{kind}__{ch}"] = res.channels[ch]
            summary: dict[str, Any] = {"metrics": per_controller, "speed_rpm": cfg.speed_rpm}
            return SweepMemberResult(
                member.index,
                status,
                "",
                metrics_of(summary),
                time.perf_counter() - t0,
                summary,
                channels if keep_signals else None,
            )
        from engine_core.runs import execute

        outcome = execute(cfg)
        return SweepMemberResult(
            member.index,
            outcome.status,
            outcome.reason,
            metrics_of(outcome.summary),
            time.perf_counter() - t0,
            outcome.summary,
            outcome.channels if keep_signals else None,
        )
    except EngineCoreError as exc:
        return SweepMemberResult(member.index, "failed", str(exc), {}, time.perf_counter() - t0)


@single_blas_thread
def run_sweep_members(prepared: Prepared, members: list[SweepMember], keep_signals: bool = False) -> list[SweepMemberResult]:
    """Run a batch of members in order (the unit of work an executor ships to a worker).

    With one BLAS thread: each member builds its controllers from small matrices, and two worker
    processes each waking a two-thread BLAS pool on two cores ran the local pool at the rate of
    one process (14.7 members/s, 28.5 with one thread; ``bench/bench_sweep.py``).
    """
    return [run_sweep_member(prepared, m, keep_signals=keep_signals) for m in members]


def run_sweep_serially(
    config: SweepConfig,
    *,
    max_duration_s: float = DEFAULT_MAX_DURATION_S,
    on_progress: Callable[[float, str], None] | None = None,
    should_cancel: Callable[[], bool] | None = None,
) -> tuple[list[SweepMember], list[SweepMemberResult]]:
    """Every member in this process, one after another (the CLI's path and the tests' reference)."""
    members = expand_sweep(config, max_duration_s=max_duration_s)
    prepared = prepare_sweep(config.base)
    results = []
    for m in members:
        if should_cancel is not None and should_cancel():
            break
        results.append(run_sweep_member(prepared, m))
        if on_progress is not None:
            on_progress(len(results) / len(members), f"{len(results)} of {len(members)} members")
    return members, results


def sweep_summary(config: SweepConfig, results: list[SweepMemberResult], n_members: int) -> SweepSummary:
    """Counts by status and, per metric, min / mean / max over the succeeded members."""
    by_status: dict[str, int] = {}
    for r in results:
        by_status[r.status] = by_status.get(r.status, 0) + 1
    ok = [r for r in results if r.status in ("succeeded", "tripped")]
    stats = {}
    for name in sorted({n for r in ok for n in r.metrics}):
        values = np.array([r.metrics[name] for r in ok if name in r.metrics])
        stats[name] = MetricStats(min=float(values.min()), mean=float(values.mean()), max=float(values.max()))
    return SweepSummary(
        n_members=n_members,
        n_done=len(results),
        by_status=by_status,
        design="grid" if config.grid else "monte_carlo",
        fields=list(config.grid or (config.monte_carlo.distributions if config.monte_carlo else {})),
        base_kind=config.base.get("kind"),
        metric_stats=stats,
    )
