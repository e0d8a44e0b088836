"""The README's two set-up commands, in the order that once broke the CLI, in a fresh venv.

``pip install .`` then ``enginebench run`` used to write numba's cache into
``site-packages/engine_core``; the test command's editable install then left that folder
behind, it shadowed the editable package and every ``enginebench`` command failed with an
``ImportError``.  Here both installs run in a new venv, on a copy of the repository, with a
fresh user cache; the dependencies come from this environment (a ``.pth`` line, no download),
so the test exercises the project's own packaging and cache placement, not PyPI.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _readme_setup_commands() -> tuple[str, str]:
    """The two fenced commands under "## Set up" in the README: (dashboard, tests)."""
    text = (ROOT / "README.md").read_text()
    section = text.split("## Set up", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```bash\n(.*?)\n```", section, flags=re.S)
    assert len(blocks) == 2, f"expected exactly two set-up commands, found {len(blocks)}"
    return blocks[0].strip(), blocks[1].strip()


def test_readme_commands_agree_on_an_editable_install() -> None:
    serve, tests = _readme_setup_commands()
    assert "pip install -e ." in serve and serve.endswith("enginebench serve")
    assert tests == "bash scripts/test.sh"
    assert 'pip install -q -e ".[test]"' in (ROOT / "scripts" / "test.sh").read_text()


@pytest.mark.skipif(shutil.which("git") is None, reason="needs git to copy the tracked tree")
def test_installed_then_editable_install_keeps_the_cli_working(tmp_path: Path) -> None:
    repo = tmp_path / "repo"
    shutil.copytree(
        ROOT,
        repo,
        ignore=shutil.ignore_patterns(
            ".venv",
            ".git",
            ".numba-cache",
            ".pytest_cache",
            ".mypy_cache",
            ".ruff_cache",
            ".hypothesis",
            "build",
            "*.egg-info",
            "enginebench-data",
            "test-artifacts",
            "__pycache__",
        ),
    )
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    site = Path(
        subprocess.run(
            [py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], capture_output=True, text=True, check=True
        ).stdout.strip()
    )
    (site / "zz_outer_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "PYTHONPATH", "VIRTUAL_ENV")}
    env.update(XDG_CACHE_HOME=str(tmp_path / "cache"), PATH=f"{venv / 'bin'}{os.pathsep}{env['PATH']}")
    cli = venv / "bin" / "enginebench"

    def sh(*cmd: str | Path) -> subprocess.CompletedProcess[str]:
        res = subprocess.run([str(c) for c in cmd], cwd=repo, env=env, capture_output=True, text=True, timeout=400)
        assert res.returncode == 0, f"{cmd}: {res.stdout[-2000:]}{res.stderr[-2000:]}"
        return res

    sh(py, "-m", "pip", "install", "-q", "--no-deps", ".")  # an ordinary install, as users often do first
    assert "status: succeeded" in sh(cli, "run", "examples/steps.json").stdout
    assert not list((site / "engine_core").rglob("*.nbi")), "numba's cache was written into the installed package"
    assert list((tmp_path / "cache" / "enginebench" / "numba").rglob("*.nbi")), "numba's cache is not in the user cache"

    sh(py, "-m", "pip", "install", "-q", "--no-deps", "-e", ".")  # what both README commands now do
    assert not (site / "engine_core").exists(), "the uninstalled package left files behind"
    assert "status: succeeded" in sh(cli, "run", "examples/steps.json").stdout
    where = sh(py, "-c", "import engine_core; print(engine_core.__file__)").stdout.strip()
    assert Path(where).is_relative_to(repo)
