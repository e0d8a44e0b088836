"""Shared test fixtures."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(os.path.dirname(__file__), "..", ".numba-cache"))


@pytest.fixture
def rng():
    import numpy as np

    return np.random.default_rng(12345)
