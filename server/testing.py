"""Start and stop a real server in a subprocess, for the server and browser test suites.

:func:`start_server` runs ``uvicorn`` on 127.0.0.1 (a free port unless given) in its own
process group with the data directory given, and waits until ``/api/health`` answers and
the workers are warm.  :func:`stop_server` ends that process group (the server and its
worker processes), and only that group.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_server(
    data_dir: str | os.PathLike[str],
    port: int | None = None,
    *,
    env: dict[str, str] | None = None,
    timeout_s: float = 60.0,
    wait_for_workers: bool = True,
) -> tuple[subprocess.Popen[bytes], str]:
    """Start ``uvicorn --factory server.app:factory``; returns the process and its base URL.

    ``env`` adds ``ENGINEBENCH_*`` settings (e.g. ``{"ENGINEBENCH_MAX_WORKERS": "1"}``).
    """
    port = port or free_port()
    data = Path(data_dir)
    data.mkdir(parents=True, exist_ok=True)
    full_env = {**os.environ, "ENGINEBENCH_DATA_DIR": str(data), "ENGINEBENCH_PORT": str(port), **(env or {})}
    log = open(data / f"server-{port}.log", "ab")  # noqa: SIM115 - the child keeps the handle
    proc = subprocess.Popen(
        [sys.executable, "-m", "uvicorn", "--factory", "server.app:factory", "--host", "127.0.0.1", "--port", str(port),
         "--ws", "websockets-sansio", "--log-level", "warning"],
        env=full_env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
    )
    log.close()
    base_url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + timeout_s
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"server exited with {proc.returncode}; see {data / f'server-{port}.log'}")
        try:
            r = httpx.get(f"{base_url}/api/health", timeout=2.0)
            if r.status_code == 200 and (r.json()["workers_ready"] or not wait_for_workers):
                return proc, base_url
        except httpx.HTTPError:
            pass
        if time.monotonic() > deadline:
            stop_server(proc)
            raise TimeoutError(f"server on {base_url} not ready after {timeout_s:g} s")
        time.sleep(0.1)


def stop_server(proc: subprocess.Popen[bytes], *, timeout_s: float = 15.0) -> None:
    """Stop the server's process group: SIGTERM, then SIGKILL after ``timeout_s``."""
    try:
        pgid = os.getpgid(proc.pid)
    except ProcessLookupError:
        pgid = proc.pid
    if proc.poll() is None:
        os.killpg(pgid, signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=timeout_s)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(pgid, signal.SIGKILL)  # leftover workers of this group only
    proc.wait(timeout=5)
