"""numba's cache directory: the caller's choice, else a user cache directory, never the package."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _numba_dir(env: dict[str, str]) -> str:
    code = "import engine_core, os, numba; print(os.environ['NUMBA_CACHE_DIR']); print(numba.config.CACHE_DIR)"
    base = {
        k: v
        for k, v in __import__("os").environ.items()
        if k not in ("NUMBA_CACHE_DIR", "ENGINEBENCH_CACHE_DIR", "XDG_CACHE_HOME")
    }
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT, env={**base, **env})
    env_dir, numba_dir = out.stdout.split()
    assert env_dir == numba_dir
    return env_dir


def test_cache_dir_order_of_precedence(tmp_path: Path) -> None:
    assert _numba_dir({"NUMBA_CACHE_DIR": str(tmp_path / "mine")}) == str(tmp_path / "mine")
    assert _numba_dir({"ENGINEBENCH_CACHE_DIR": str(tmp_path / "eb")}) == str(tmp_path / "eb" / "numba")
    assert _numba_dir({"XDG_CACHE_HOME": str(tmp_path / "xdg")}) == str(tmp_path / "xdg" / "enginebench" / "numba")
    assert not _numba_dir({}).startswith(str(ROOT / "engine_core"))
