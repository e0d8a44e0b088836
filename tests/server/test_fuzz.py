"""Schemathesis fuzz of the API against its own OpenAPI schema on a real server: no 5xx, ever.

Bounded: 30 examples per operation; run lengths capped by the server's settings so any
valid run the fuzzer creates finishes in well under a second.  The WebSocket is not in
the OpenAPI schema and is covered by the subprocess-server tests.  (The schemathesis
pytest plugin's ``from_fixture`` does not work with this pytest, so each operation's
strategy is driven by hypothesis directly.)
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import not_a_server_error

from server.testing import start_server, stop_server

MAX_EXAMPLES = 30


@pytest.fixture(scope="module")
def fuzz_schema(tmp_path_factory: pytest.TempPathFactory) -> Iterator[schemathesis.BaseSchema]:
    env = {
        "ENGINEBENCH_MAX_RUN_DURATION_S": "5",
        "ENGINEBENCH_MAX_LIVE_SESSIONS": "2",
        "ENGINEBENCH_MAX_WORKERS": "1",
        "ENGINEBENCH_MAX_BODY_BYTES": "200000",
    }
    proc, base_url = start_server(tmp_path_factory.mktemp("fuzz-data"), env=env)
    try:
        yield schemathesis.openapi.from_url(f"{base_url}/openapi.json")
    finally:
        stop_server(proc)


def test_api_never_answers_5xx(fuzz_schema: schemathesis.BaseSchema) -> None:
    operations = [result.ok() for result in fuzz_schema.get_all_operations()]
    assert len(operations) >= 15
    for operation in operations:

        @given(case=operation.as_strategy())
        @settings(
            max_examples=MAX_EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True, database=None
        )
        def check(case: schemathesis.Case) -> None:
            case.call_and_validate(checks=[not_a_server_error], timeout=30)

        check()
