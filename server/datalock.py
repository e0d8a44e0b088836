"""One server per data directory: an exclusive ``flock`` on ``data_dir/enginebench.lock``.

The lock is held by an open file descriptor, so the kernel releases it when the holder
dies, however it dies (no stale lock after ``kill -9``).  The file names its holder (pid,
host name, address, start time), which is what a second server reports when it refuses
to start.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from pathlib import Path
from typing import IO


class DataDirLocked(RuntimeError):
    """Another server holds the data directory."""


class DataDirLock:
    """Hold ``data_dir``'s lock for the life of a server."""

    def __init__(self, data_dir: Path, *, address: str = "") -> None:
        self.path = data_dir / "enginebench.lock"
        self.address = address
        self._fh: IO[str] | None = None

    def acquire(self) -> None:
        """Take the lock or raise :class:`DataDirLocked` naming the current holder."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fh = self.path.open("a+")
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "unknown"
            fh.close()
            raise DataDirLocked(
                f"the data directory {self.path.parent.resolve()} is in use by another EngineBench server ({holder}); "
                "stop it or give this one another --data-dir"
            ) from None
        fh.seek(0)
        fh.truncate()
        fh.write(
            json.dumps(
                {
                    "pid": os.getpid(),
                    "host": socket.gethostname(),
                    "address": self.address,
                    "started_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                }
            )
        )
        fh.flush()
        self._fh = fh

    def release(self) -> None:
        if self._fh is not None:
            self._fh.close()  # closing the descriptor drops the flock
            self._fh = None
