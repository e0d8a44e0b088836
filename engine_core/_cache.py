"""Where numba keeps its compile cache: a user cache directory, never the installed package.

numba writes its cache next to the source file unless ``NUMBA_CACHE_DIR`` is set.  For an
installed (non-editable) package that is ``site-packages/engine_core/...``: files pip does not
know of, which survive ``pip uninstall`` and then shadow a later editable install.
:func:`configure_numba_cache` points numba at ``$ENGINEBENCH_CACHE_DIR``, else
``$XDG_CACHE_HOME/enginebench/numba``, else ``~/.cache/enginebench/numba``, unless the caller
already chose a ``NUMBA_CACHE_DIR``.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


def default_numba_cache_dir() -> Path:
    """The per-user numba cache directory of EngineBench."""
    if os.environ.get("ENGINEBENCH_CACHE_DIR"):
        return Path(os.environ["ENGINEBENCH_CACHE_DIR"]) / "numba"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "enginebench" / "numba"


def configure_numba_cache() -> None:
    """Set ``NUMBA_CACHE_DIR`` (if unset) before numba is configured; re-read numba's config if it already was."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    os.environ["NUMBA_CACHE_DIR"] = str(default_numba_cache_dir())
    if "numba" in sys.modules:  # imported by the caller first: its config was read without our directory
        from numba.core import config

        config.reload_config()
