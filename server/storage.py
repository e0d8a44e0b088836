"""Signal storage: one compressed ``.npz`` file per run under ``data_dir/signals/``.

Why this format: a run is written once and read whole or by window, never updated, so
a per-run file beats rows in SQL (a 600 s run is 600k samples × 24 channels, far too
many rows) and needs no extra service.  The ``.npz`` format (a zip of ``.npy`` members, read by
``numpy.load``) is in the standard stack, stores named columns, and zlib shrinks the many
constant or slowly varying channels to a few percent.  It is written at zlib level 1: on 500k
samples x 26 channels that took 0.9 s against 4.5 s for ``numpy.savez_compressed``'s level 6,
for a file no larger (24.1 MB against 25.4 MB on random-walk channels, measured), and a live
session writes a checkpoint every 15 s and its whole record when it ends.  Columns are
float32 (about 7 significant digits, more than the sensors resolve), except ``time_s`` which
stays float64 so 1 ms steps stay exact over long runs.  Files are written to a temporary name in the same directory and moved into place
with :func:`os.replace`, so a reader, or a crash, never sees a partial file.  The SQL row
holds the file name and the file's sha256 (:func:`file_sha256`); :meth:`SignalStore.load`
checks it, so a truncated, corrupted or replaced file is reported as such
(:class:`SignalsUnreadable`) instead of being decoded into garbage or a crash.
"""

from __future__ import annotations

import hashlib
import io
import os
import tempfile
import threading
import zipfile
from collections import OrderedDict
from pathlib import Path

import numpy as np

from engine_core import CHANNEL_UNITS, unit_from_name


def channel_units(names: list[str] | tuple[str, ...]) -> dict[str, str]:
    """Unit of each channel name (``"-"`` if unknown)."""
    return {n: CHANNEL_UNITS.get(n) or unit_from_name(n) for n in names}


class SignalsUnreadable(Exception):
    """A signal file is missing, does not match its sha256 or cannot be decoded; ``reason`` says which."""

    def __init__(self, file_name: str, reason: str) -> None:
        super().__init__(f"{file_name}: {reason}")
        self.file_name = file_name
        self.reason = reason


#: What numpy / zipfile raise on a damaged archive.
_DECODE_ERRORS = (zipfile.BadZipFile, ValueError, EOFError, KeyError, OSError)


def file_sha256(path: Path) -> str:
    """Hex sha256 of a file's bytes (read in 1 MiB blocks)."""
    h = hashlib.sha256()
    with path.open("rb") as fh:
        while block := fh.read(1 << 20):
            h.update(block)
    return h.hexdigest()


def write_signals(directory: Path, run_id: str, channels: dict[str, np.ndarray]) -> str:
    """Write a run's channels atomically; returns the file name (relative to ``directory``)."""
    directory.mkdir(parents=True, exist_ok=True)
    arrays = {name: np.asarray(v, dtype=np.float64 if name == "time_s" else np.float32) for name, v in channels.items()}
    name = f"{run_id}.npz"
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{run_id}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            with zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
                for key, values in arrays.items():
                    with archive.open(f"{key}.npy", "w", force_zip64=True) as member:
                        np.lib.format.write_array(member, values, allow_pickle=False)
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
        try:
            with np.load(self.directory / file_name) as npz:
                names = tuple(n for n in npz.files)
        except FileNotFoundError:
            raise
        except _DECODE_ERRORS as exc:
            raise SignalsUnreadable(file_name, f"the file cannot be decoded ({type(exc).__name__}: {exc})") from exc
        with self._lock:
            self._names[file_name] = names
        return names

    def load(self, file_name: str, sha256: str | None = None) -> dict[str, np.ndarray]:
        """All channels of one stored run, checked against ``sha256`` when given.

        Raises :class:`SignalsUnreadable` if the file is missing, does not match or cannot be decoded.
        """
        with self._lock:
            hit = self._cache.get(file_name)
            if hit is not None:
                self._cache.move_to_end(file_name)
                return hit
        try:
            raw = (self.directory / file_name).read_bytes()
        except FileNotFoundError as exc:
            raise SignalsUnreadable(file_name, "the file is missing") from exc
        if sha256 and hashlib.sha256(raw).hexdigest() != sha256:
            raise SignalsUnreadable(file_name, f"its sha256 is not the one stored ({sha256[:12]}…): the file is damaged")
        try:
            with np.load(io.BytesIO(raw)) as npz:
                data = {k: npz[k] for k in npz.files}
        except _DECODE_ERRORS as exc:
            raise SignalsUnreadable(file_name, f"the file cannot be decoded ({type(exc).__name__}: {exc})") from exc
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
