"""Signal storage: one compressed ``.npz`` file per run under ``data_dir/signals/``.

Why this format: a run is written once and read whole or by window, never updated, so
a per-run file beats rows in SQL (a 600 s run is 600k samples × 24 channels, far too
many rows) and needs no extra service.  ``numpy.savez_compressed`` is in the standard
stack, stores named columns, and zlib shrinks the many constant or slowly varying
channels to a few percent.  Columns are float32 (about 7 significant digits, more than the
sensors resolve), except ``time_s`` which stays float64 so 1 ms steps stay exact over long
runs.  Files are written to a temporary name in the same directory and moved into place
with :func:`os.replace`, so a reader, or a crash, never sees a partial file.  The SQL row
holds only the file name.
"""

from __future__ import annotations

import os
import tempfile
import threading
from collections import OrderedDict
from pathlib import Path

import numpy as np

from engine_core.plant.layout import CHANNEL_UNITS
from engine_core.units import unit_from_name


def channel_units(names: list[str] | tuple[str, ...]) -> dict[str, str]:
    """Unit of each channel name (``"-"`` if unknown)."""
    return {n: CHANNEL_UNITS.get(n) or unit_from_name(n) for n in names}


def write_signals(directory: Path, run_id: str, channels: dict[str, np.ndarray]) -> str:
    """Write a run's channels atomically; returns the file name (relative to ``directory``)."""
    directory.mkdir(parents=True, exist_ok=True)
    arrays = {
        name: np.asarray(v, dtype=np.float64 if name == "time_s" else np.float32) for name, v in channels.items()
    }
    name = f"{run_id}.npz"
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{run_id}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, directory / name)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return name


class SignalStore:
    """Reads signal files, keeping the few most recently used runs decoded in memory."""

    def __init__(self, directory: Path, cache_runs: int = 4) -> None:
        self.directory = directory
        self._cache: OrderedDict[str, dict[str, np.ndarray]] = OrderedDict()
        self._cache_runs = cache_runs
        self._lock = threading.Lock()
        self._names: dict[str, tuple[str, ...]] = {}

    def names(self, file_name: str) -> tuple[str, ...]:
        """Channel names of one stored run (reads only the archive's directory; cached)."""
        with self._lock:
            hit = self._names.get(file_name)
        if hit is not None:
            return hit
        with np.load(self.directory / file_name) as npz:
            names = tuple(n for n in npz.files)
        with self._lock:
            self._names[file_name] = names
        return names

    def load(self, file_name: str) -> dict[str, np.ndarray]:
        """All channels of one stored run."""
        with self._lock:
            hit = self._cache.get(file_name)
            if hit is not None:
                self._cache.move_to_end(file_name)
                return hit
        with np.load(self.directory / file_name) as npz:
            data = {k: npz[k] for k in npz.files}
        with self._lock:
            self._cache[file_name] = data
            while len(self._cache) > self._cache_runs:
                self._cache.popitem(last=False)
        return data

    def delete(self, file_name: str) -> None:
        with self._lock:
            self._cache.pop(file_name, None)
            self._names.pop(file_name, None)
        (self.directory / file_name).unlink(missing_ok=True)
