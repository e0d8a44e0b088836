"""Shared test fixtures."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(os.path.dirname(__file__), "..", ".numba-cache"))
#: The in-process TestClient sends ``Host: testserver``; the server's default allowlist is loopback only.
TEST_ALLOWED_HOSTS = '["127.0.0.1", "localhost", "::1", "testserver"]'
os.environ.setdefault("ENGINEBENCH_ALLOWED_HOSTS", TEST_ALLOWED_HOSTS)


@pytest.fixture
def rng():
    import numpy as np

    return np.random.default_rng(12345)
