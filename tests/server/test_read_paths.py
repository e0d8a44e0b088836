"""The fast SQLite read path (raw sqlite3, inline on the event loop) answers exactly like the ORM path."""

from __future__ import annotations

import datetime as dt

import pytest
from fastapi.testclient import TestClient

from server.services import ListQuery
from tests.server.conftest import wait_terminal


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)  # FastReader is SQLite-only
def test_fast_reads_match_orm_reads(client: TestClient) -> None:
    ids = [
        client.post("/api/runs", json={"kind": "bench", "duration_s": 0.2, "label": f"a_b%{i}"}).json()["id"] for i in range(12)
    ]
    client.patch(f"/api/runs/{ids[3]}", json={"notes": "Sweep 100%"})
    for rid in ids:  # settled, so both paths read the same state
        wait_terminal(client, rid)
    service = client.app.state.service  # type: ignore[attr-defined]
    fast = service.db.fast
    assert fast is not None
    now = dt.datetime.now(dt.UTC)
    queries = [
        ListQuery(),
        ListQuery(q="B%1"),
        ListQuery(q="sweep"),
        ListQuery(q="_"),
        ListQuery(sort="duration", limit=5, offset=2),
        ListQuery(sort="-wall_duration"),
        ListQuery(status="queued"),
        ListQuery(kind="bench", created_after=now - dt.timedelta(minutes=1)),
        ListQuery(created_before=now),
        ListQuery(created_after=now + dt.timedelta(minutes=1)),
    ]

    def both(call):  # fast path, then the ORM path (fresh cache generation for each)
        service.db.generation += 1
        a = client.portal.call(call)  # type: ignore[union-attr]
        service.db.fast = None
        try:
            service.db.generation += 1
            b = client.portal.call(call)  # type: ignore[union-attr]
        finally:
            service.db.fast = fast
        return a, b

    for q in queries:
        a, b = both(lambda q=q: service.history.list_json(q))
        assert a == b, q
    for rid in ids[:3]:
        a, b = both(lambda rid=rid: service.history.get_json(rid))
        assert a == b
    assert client.get("/api/runs", params={"limit": 1}).json()["items"][0]["created_at"].endswith("Z")
