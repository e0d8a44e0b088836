"""Start and stop a real server in a subprocess, for the server and browser test suites.

:func:`start_server` runs ``uvicorn`` on 127.0.0.1 (a free port unless given) in its own
process group with the data directory given, and waits until ``/api/health`` answers and
the workers are warm.  :func:`stop_server` ends that process group (the server and its
worker processes), and only that group.  :func:`postgres_database` makes a throwaway
PostgreSQL database per test on the server named by ``ENGINEBENCH_TEST_POSTGRES_URL``.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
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
        [
            sys.executable,
            "-m",
            "uvicorn",
            "--factory",
            "server.app:factory",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--ws",
            "websockets-sansio",
            "--log-level",
            "warning",
        ],
        env=full_env,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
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


#: Where the tests find a PostgreSQL server to create their throwaway databases on (trust auth).
POSTGRES_ADMIN_URL_ENV = "ENGINEBENCH_TEST_POSTGRES_URL"
DEFAULT_POSTGRES_ADMIN_URL = "postgresql+psycopg://postgres@127.0.0.1:5432/test"


def postgres_admin_url() -> str:
    """URL of the PostgreSQL database used to create and drop the tests' own databases."""
    return os.environ.get(POSTGRES_ADMIN_URL_ENV) or DEFAULT_POSTGRES_ADMIN_URL


def postgres_reachable(timeout_s: float = 3.0) -> str | None:
    """``None`` if the admin PostgreSQL answers, else why not."""
    import psycopg
    from sqlalchemy.engine import make_url

    url = make_url(postgres_admin_url())
    try:
        psycopg.connect(
            url.set(drivername="postgresql").render_as_string(hide_password=False), connect_timeout=max(1, int(timeout_s))
        ).close()
    except psycopg.Error as exc:
        return f"{url.render_as_string(hide_password=True)}: {exc}".strip()
    return None


@contextlib.contextmanager
def postgres_database(prefix: str = "ebtest") -> Iterator[str]:
    """A new, empty PostgreSQL database for one test; dropped afterwards (connections and all)."""
    import uuid

    import psycopg
    from sqlalchemy.engine import make_url

    admin = make_url(postgres_admin_url())
    dsn = admin.set(drivername="postgresql").render_as_string(hide_password=False)
    name = f"{prefix}_{uuid.uuid4().hex[:16]}"
    with psycopg.connect(dsn, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    try:
        yield admin.set(database=name).render_as_string(hide_password=False)
    finally:
        with psycopg.connect(dsn, autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
