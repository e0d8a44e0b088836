"""The code version stored with every run: ``engine_core.__version__`` plus ``git describe``."""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path

import engine_core


@functools.cache
def code_version() -> str:
    """``"0.1.0"`` or ``"0.1.0+<git describe>"`` when the source tree is a git checkout."""
    root = Path(engine_core.__file__).resolve().parent.parent
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--tags"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
        desc = out.stdout.strip() if out.returncode == 0 else ""
    except (OSError, subprocess.SubprocessError):
        desc = ""
    return f"{engine_core.__version__}+{desc}" if desc else engine_core.__version__
