"""Every server setting is described, bounded where numeric, and carries its unit in its name."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from server.settings import Settings

#: Numeric settings that count things (no physical unit): the suffix says what is counted.
COUNT_SUFFIXES = (
    "_workers",
    "_jobs",
    "_sessions",
    "_frames",
    "_bytes",
    "_points",
    "_connections",
    "_clients",
    "_runs",
    "_attempts",
    "_users",
    "_tokens",
    "_members",
    "_rows",
    "_samples",
    "_count",
    "_threads",
    "port",
)
#: Unit suffixes of physical quantities.
UNIT_SUFFIX = re.compile(r"_(s|ms|hz|rpm|nm|deg|kpa|pa|a|v|mb|gb|percent|factor|days)$")


@pytest.mark.parametrize("name", sorted(Settings.model_fields))
def test_setting_is_described(name: str) -> None:
    assert (Settings.model_fields[name].description or "").strip(), f"{name} has no description"


@pytest.mark.parametrize("name", sorted(n for n, f in Settings.model_fields.items() if f.annotation in (int, float)))
def test_numeric_setting_names_its_unit_or_what_it_counts(name: str) -> None:
    assert UNIT_SUFFIX.search(name) or name.endswith(COUNT_SUFFIXES), f"{name}: add its unit (or what it counts) to the name"


@pytest.mark.parametrize(
    ("env", "hosts"),
    [
        ("localhost,bench.lab", ["localhost", "bench.lab"]),
        ('["localhost", "bench.lab"]', ["localhost", "bench.lab"]),
        (" a , b ,", ["a", "b"]),
    ],
)
def test_allowed_hosts_are_comma_separated_or_a_json_list(monkeypatch: pytest.MonkeyPatch, env: str, hosts: list[str]) -> None:
    """Found by the newcomer: the README's comma-separated form crashed the server with a traceback."""
    monkeypatch.setenv("ENGINEBENCH_ALLOWED_HOSTS", env)
    assert Settings().allowed_hosts == hosts


def test_a_bad_setting_is_a_cli_error_naming_the_variable(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    from server.cli import main

    monkeypatch.setenv("ENGINEBENCH_HEADER_TIMEOUT_S", "-1")
    assert main(["serve", "--port", "8999", "--data-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "ENGINEBENCH_HEADER_TIMEOUT_S" in err and "greater than 0" in err and "Traceback" not in err
