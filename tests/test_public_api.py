"""engine_core's one public API: declared once, loaded lazily, documented, and all that server imports."""

from __future__ import annotations

import ast
import inspect
import subprocess
import sys
from pathlib import Path

import engine_core

ROOT = Path(__file__).resolve().parents[1]


def _imports_from_engine_core(path: Path) -> list[tuple[str, list[str], int]]:
    tree = ast.parse(path.read_text())
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "engine_core":
            found.append((node.module, [a.name for a in node.names], node.lineno))
        elif isinstance(node, ast.Import):
            found += [(a.name, [], node.lineno) for a in node.names if a.name.startswith("engine_core.")]
    return found


def test_server_imports_only_the_public_api() -> None:
    public = set(engine_core.__all__)
    bad = []
    for path in sorted((ROOT / "server").rglob("*.py")):
        for module, names, line in _imports_from_engine_core(path):
            if module != "engine_core" or not set(names) <= public:
                bad.append(f"{path.relative_to(ROOT)}:{line}: from {module} import {', '.join(names)}")
    assert not bad, "server must import engine_core's public names only:\n" + "\n".join(bad)


def test_public_names_are_declared_once_for_runtime_and_type_checkers() -> None:
    tree = ast.parse((ROOT / "engine_core" / "__init__.py").read_text())
    typed: dict[str, str] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            for imp in node.body:
                assert isinstance(imp, ast.ImportFrom) and imp.module
                typed.update({a.name: imp.module for a in imp.names})
    assert typed == engine_core._PUBLIC
    assert sorted(engine_core.__all__) == sorted(["__version__", *engine_core._PUBLIC])


def test_every_public_name_resolves_and_is_documented() -> None:
    undocumented = []
    for name in engine_core._PUBLIC:
        value = getattr(engine_core, name)
        if (inspect.isclass(value) or inspect.isfunction(value)) and not (value.__doc__ or "").strip():
            undocumented.append(name)
    assert not undocumented, f"public names without a docstring: {undocumented}"


def test_importing_engine_core_is_lazy() -> None:
    """``import engine_core`` loads no numerics; a run document's parser loads no identification or control."""
    code = (
        "import sys\n"
        "def loaded(*prefixes): return sum(m.startswith(prefixes) for m in sys.modules)\n"
        "import engine_core\n"
        "a = loaded('engine_core.', 'numba', 'scipy')\n"
        "from engine_core import parse_run_config\n"
        "b = loaded('engine_core.identification', 'engine_core.control', 'engine_core.studies')\n"
        "print(a, b)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.split() == ["1", "0"]  # engine_core._cache only
