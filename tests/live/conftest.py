"""Stored-model documents for the engine's closed-loop modes: identified once per test session."""

from __future__ import annotations

from typing import Any

import pytest

from engine_core.config import IdentificationConfig
from engine_core.identification.experiment import run_identification

#: Scheduling points of the test designs [deg]: two, so the gain schedule interpolates between them.
POINTS_DEG = (5.0, 10.0)


@pytest.fixture(scope="session")
def stored_models() -> list[dict[str, Any]]:
    """SS and TF model documents at each of :data:`POINTS_DEG`, 2000 rpm, as the run history stores them."""
    docs: list[dict[str, Any]] = []
    for k, a in enumerate(POINTS_DEG):
        cfg = IdentificationConfig(kind="identification", throttle_deg=a, methods=["ss", "tf"], validation=["steps"], seed=k)
        docs.extend(run_identification(cfg)["models"])
    return docs


def engine_control(models: list[dict[str, Any]], **extra: Any) -> dict[str, Any]:
    """An ``engine_control`` document on the stored models (ids ``m0``, ``m1``, ...)."""
    return {
        "schedule_throttle_deg": list(POINTS_DEG),
        "fixed_throttle_deg": 5.0,
        "model_ids": [f"m{k}" for k in range(len(models))],
        "models": models,
        **extra,
    }
