"""The Dask worker plugin of sweeps (imported only when a Dask scheduler is configured)."""

from __future__ import annotations

from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin


class WarmUpPlugin(WorkerPlugin):
    """Compile (or load the cached compile of) the simulator once per worker, before its first task."""

    def setup(self, worker: Any) -> None:
        from engine_core import execute, parse_run_config

        execute(parse_run_config({"kind": "bench", "duration_s": 0.01}))
