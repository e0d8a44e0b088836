"""Each air-path relation has one definition (engine.py) that the kernel, the steady-state
solver, the continuous-time model and the reference integration all call."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

PLANT = Path(__file__).resolve().parents[2] / "engine_core" / "plant"

#: Constants read only by the relation that owns them (their assignment in bench.py aside).
OWNED = [
    "C_PEM_OFFSET",
    "C_PEM_PER_FLOW",
    "C_PEM_BOOST",
    "C_BOOST_A0",
    "C_K_LOSS",
    "C_TAU_TC0",
    "C_W_TC0",
    "C_VD_M3",
    "C_IND_DEG",
    "C_AFS_LAMBDA",
]


@pytest.mark.parametrize("name", OWNED)
def test_air_path_constant_is_read_in_engine_py_only(name: str) -> None:
    readers = []
    for path in PLANT.glob("*.py"):
        for line in path.read_text().splitlines():
            if re.search(rf"c\[(L\.)?{name}\]", line) and not re.match(rf"\s*c\[L\.{name}\] = ", line):
                readers.append(path.name)
    assert set(readers) == {"engine.py"}, f"{name} read in {sorted(set(readers))}"
