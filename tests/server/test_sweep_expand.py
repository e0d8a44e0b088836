"""Sweep expansion (engine_core.sweep): grids, Monte Carlo draws, validation messages.

Oracles: a grid's members are exactly ``itertools.product`` of its value lists; Monte Carlo
draws are reproducible from the seed and follow their distribution (uniform within bounds;
the normal sample mean within 5 standard errors, a 1-in-10^6 false alarm); a bad varied value
is refused naming the varied field.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from engine_core.config import SweepConfig, parse_run_config
from engine_core.errors import ConfigError
from engine_core.sweep import expand_sweep, member_inputs, metrics_of, run_sweep_serially, sweep_batch_size, sweep_batches

BASE = {"kind": "bench", "duration_s": 0.5, "throttle": {"type": "constant", "value_deg": 5.0}}


def _sweep(**kw: object) -> SweepConfig:
    cfg = parse_run_config({"kind": "sweep", "base": BASE, **kw})
    assert isinstance(cfg, SweepConfig)
    return cfg


@settings(max_examples=40, deadline=None)
@given(st.lists(st.lists(st.floats(0.05, 0.5), min_size=1, max_size=4), min_size=1, max_size=3))
def test_grid_members_are_the_cartesian_product(value_lists: list[list[float]]) -> None:
    paths = ["plant.shaft.inertia_kgm2", "throttle.value_deg", "noise.speed_noise_rpm"][: len(value_lists)]
    cfg = _sweep(grid=dict(zip(paths, value_lists, strict=True)))
    members = expand_sweep(cfg)
    assert [tuple(m.inputs.values()) for m in members] == list(itertools.product(*value_lists))
    for m in members:  # the member document is the base with the varied fields set, nothing else changed
        assert m.doc["plant"]["shaft"]["inertia_kgm2"] == m.inputs["plant.shaft.inertia_kgm2"]
        assert m.doc["duration_s"] == 0.5 and m.doc["kind"] == "bench"


def test_monte_carlo_draws_are_seeded_and_distributed() -> None:
    mc = {
        "samples": 2000,
        "distributions": {
            "plant.shaft.inertia_kgm2": {"type": "uniform", "low": 0.1, "high": 0.3},
            "noise.speed_noise_rpm": {"type": "normal", "mean": 1.0, "std": 0.1},
        },
    }
    a = member_inputs(_sweep(monte_carlo=mc, seed=7))
    assert a == member_inputs(_sweep(monte_carlo=mc, seed=7))  # reproducible
    assert a != member_inputs(_sweep(monte_carlo=mc, seed=8))
    inertia = np.array([m["plant.shaft.inertia_kgm2"] for m in a])
    noise = np.array([m["noise.speed_noise_rpm"] for m in a])
    assert inertia.min() >= 0.1 and inertia.max() <= 0.3
    assert abs(inertia.mean() - 0.2) < 5 * (0.2 / np.sqrt(12)) / np.sqrt(2000)
    assert abs(noise.mean() - 1.0) < 5 * 0.1 / np.sqrt(2000)
    assert abs(noise.std() - 0.1) < 0.01  # 2000 draws: relative standard error of s is 1.6 %


@pytest.mark.parametrize(
    ("doc", "field", "text"),
    [
        ({"grid": {"plant.shaft.inertia_kgm2": [0.2, -1.0]}}, "grid.plant.shaft.inertia_kgm2", "member 1"),
        ({"grid": {"plant.shaft.mass_kg": [1.0]}}, "grid.plant.shaft.mass_kg", "not permitted"),
        (
            {"monte_carlo": {"samples": 50, "distributions": {"throttle.value_deg": {"type": "normal", "mean": 80, "std": 20}}}},
            "monte_carlo.distributions.throttle.value_deg",
            "less than or equal to 90",
        ),
        ({"grid": {}}, "<root>", "exactly one of grid"),
        ({"grid": {"seed": [1]}, "base": {"kind": "live"}}, "base.kind", "must be bench"),
        ({"grid": {"duration_s": [0.5, 900.0]}}, "grid.duration_s", "exceeds the maximum run duration"),
        ({"grid": {"seed": [1]}, "base": {**BASE, "duration_s": -1}}, "base.duration_s", "greater than 0"),
    ],
)
def test_bad_sweeps_name_the_field(doc: dict[str, object], field: str, text: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_run_config({"kind": "sweep", "base": BASE, **doc})
    assert err.value.field == field and text in err.value.message


def test_batches_cover_every_member_once() -> None:
    members = expand_sweep(_sweep(grid={"seed": list(range(23))}))
    size = sweep_batch_size(len(members), 2)
    parts = sweep_batches(members, size)
    assert [m.index for b in parts for m in b] == list(range(23)) and max(len(b) for b in parts) == size


def test_serial_run_of_a_bench_grid_matches_the_single_runs() -> None:
    """Each member's metrics equal those of the same document run on its own (the reference path)."""
    from engine_core.runs import execute

    cfg = _sweep(grid={"throttle.value_deg": [3.0, 6.0]})
    members, results = run_sweep_serially(cfg)
    assert [r.status for r in results] == ["succeeded", "succeeded"]
    for m, r in zip(members, results, strict=True):
        assert r.metrics == metrics_of(execute(parse_run_config(m.doc)).summary)
    # more throttle, more engine torque against the same speed-held dyno
    assert results[1].metrics["mean_engine_torque_last_1s_nm"] > results[0].metrics["mean_engine_torque_last_1s_nm"]
