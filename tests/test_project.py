"""Project-level checks: layering, packaging, the compose file, the CLI."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]


def test_engine_core_imports_nothing_from_server_or_web_stack() -> None:
    code = (
        "import sys, engine_core.runs, engine_core.live, engine_core.plant, engine_core.identification;"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('server', 'fastapi', 'sqlmodel', 'plotly', 'uvicorn')];"
        "print(','.join(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == ""


def test_compose_file_is_valid_and_keeps_sqlite_on_a_volume() -> None:
    doc = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    svc = doc["services"]["enginebench"]
    assert svc["build"] == "."
    assert "enginebench-data:/data" in svc["volumes"]
    assert svc["environment"]["ENGINEBENCH_DATA_DIR"] == "/data"
    assert "enginebench-data" in doc["volumes"]
    dockerfile = (ROOT / "Dockerfile").read_text()
    assert 'VOLUME ["/data"]' in dockerfile and "COPY examples" in dockerfile
    # flags in CMD would override the ENGINEBENCH_* settings compose sets
    assert 'CMD ["enginebench", "serve"]' in dockerfile
    assert {"ENGINEBENCH_HOST", "ENGINEBENCH_PORT"} <= set(svc["environment"])
    compose = shutil.which("docker-compose")
    if compose is None:
        pytest.skip("docker-compose (Debian package) is not installed; scripts/test.sh installs it")
    res = subprocess.run([compose, "-f", str(ROOT / "docker-compose.yml"), "config", "-q"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


def test_cli_run_prints_summary_json_and_writes_csv(tmp_path: Path) -> None:
    cfg = tmp_path / "c.json"
    cfg.write_text(json.dumps({"kind": "bench", "duration_s": 1.0}))
    out_csv = tmp_path / "s.csv"
    res = subprocess.run(
        [sys.executable, "-m", "server.cli", "run", str(cfg), "--json", "--out", str(out_csv)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["status"] == "succeeded"
    assert doc["final_speed_rpm"] == pytest.approx(2000.0, abs=0.01)
    header = out_csv.read_text().splitlines()[0]
    assert header.startswith("time_s [s],speed_rpm [rpm]")
    assert len(out_csv.read_text().splitlines()) == 1001
    assert b"\r" not in out_csv.read_bytes()  # one line ending throughout, as the REST export (the header was CRLF)


def test_cli_rejects_bad_config_naming_the_field(tmp_path: Path) -> None:
    cfg = tmp_path / "bad.json"
    cfg.write_text(json.dumps({"kind": "bench", "throttle": {"type": "chirp", "end_hz": 900}}))
    res = subprocess.run([sys.executable, "-m", "server.cli", "run", str(cfg)], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 2
    assert "throttle.end_hz" in res.stderr and "500" in res.stderr


def test_every_engine_core_module_has_a_test_home() -> None:
    """Each public engine_core module has a test file named for it, or a test that imports it by its path."""
    import re

    homes = {  # modules whose tests live in a file named for the larger behaviour they test
        "engine_core.control.cruise_controller": "tests/control/test_cruise.py",
        "engine_core.datasets.identify": "tests/identification/test_datasets_core.py",
        "engine_core.identification.base": "tests/identification/test_tf_hw.py",
        "engine_core.identification.estimate": "tests/identification/test_errors.py",
        "engine_core.identification.hammerstein_wiener": "tests/identification/test_tf_hw.py",
        "engine_core.identification.reconstruction": "tests/identification/test_experiment.py",
        "engine_core.live.session": "tests/live/test_safe_state.py",
        "engine_core.live.engine_control": "tests/live/test_modes.py",  # the n/T and T/n controllers
        "engine_core.previews": "tests/server/test_preview.py",
    }
    assert all((ROOT / h).is_file() for h in homes.values())
    tests = list((ROOT / "tests").rglob("test_*.py"))
    text = "\n".join(t.read_text(encoding="utf-8") for t in tests)
    names = {t.stem for t in tests}
    missing = []
    for f in sorted((ROOT / "engine_core").rglob("*.py")):
        if f.name == "__init__.py" or f.name.startswith("_"):
            continue
        dotted = ".".join(f.relative_to(ROOT).with_suffix("").parts)
        named = any(n.startswith(f"test_{f.stem}") or n.endswith(f"_{f.stem}") for n in names)
        if dotted not in homes and not named and not re.search(rf"^\s*(from|import) {re.escape(dotted)}\b", text, re.M):
            missing.append(dotted)
    assert not missing, f"engine_core modules without a test home: {missing}"
