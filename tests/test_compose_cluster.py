"""The compose ``cluster`` profile: PostgreSQL, two app replicas behind nginx, a Dask scheduler and workers.

Docker does not run on these machines: the file is checked as data and by ``docker-compose
config``; the same topology runs with real processes in tests/server/test_replicas.py and
tests/server/test_sweep.py.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]


def test_cluster_profile_wires_replicas_database_dask_and_proxy() -> None:
    doc = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    services = doc["services"]
    assert "profiles" not in services["enginebench"]  # the one-container default stays the default
    cluster = {name for name, svc in services.items() if "cluster" in svc.get("profiles", [])}
    assert cluster == {"postgres", "dask-scheduler", "dask-worker", "app1", "app2", "proxy"}
    for app in ("app1", "app2"):
        env = services[app]["environment"]
        assert (
            env["ENGINEBENCH_DATABASE_URL"].startswith("postgresql+psycopg://")
            and "@postgres:5432/" in env["ENGINEBENCH_DATABASE_URL"]
        )
        assert env["ENGINEBENCH_DASK_SCHEDULER"] == "tcp://dask-scheduler:8786"
        assert "cluster-data:/data" in services[app]["volumes"]  # one shared data dir: the signal files
        assert services[app]["depends_on"]["postgres"]["condition"] == "service_healthy"
    assert "tcp://dask-scheduler:8786" in services["dask-worker"]["command"]
    nginx = (ROOT / "deploy" / "nginx-cluster.conf").read_text()
    assert "server app1:8000;" in nginx and "server app2:8000;" in nginx and "proxy_set_header Upgrade" in nginx
    assert '"http://localhost:8080"' in services["app1"]["environment"]["ENGINEBENCH_ALLOWED_ORIGINS"]
    assert 'ARG EXTRAS=""' in (ROOT / "Dockerfile").read_text()
    compose = shutil.which("docker-compose")
    if compose is None:
        pytest.skip("docker-compose (Debian package) is not installed; scripts/test.sh installs it")
    for args in ([], ["--profile", "cluster"]):
        res = subprocess.run(
            [compose, "-f", str(ROOT / "docker-compose.yml"), *args, "config", "-q"], capture_output=True, text=True
        )
        assert res.returncode == 0, res.stderr
