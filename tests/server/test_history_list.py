"""The run list at scale, on both back ends: keyset cursors, a bounded count, and plans that read the list's indexes.

Oracles: the page order is the seeded rows sorted in Python by (sort column, id) in the sort's
direction, deleted runs left out; cursor pages concatenate to exactly that order; the count is the
Python count below the cap, and stops at the cap.  The statements the server really issues are captured and given to the
database's own planner (``EXPLAIN``), which must read the list indexes of revision 0006 and, on
PostgreSQL, the trigram GIN indexes for ``q`` (``pg_trgm`` is installed on the test server).
"""

from __future__ import annotations

import base64
import json
import sqlite3
import uuid
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import event, insert, text

from server import history
from server.app import create_app
from server.db import Database, RunRow
from server.settings import Settings
from server.testing import start_server, stop_server
from tests.server.conftest import backend_url

T0 = datetime(2026, 1, 1, tzinfo=UTC)


def _rows(n: int) -> list[dict[str, Any]]:
    """``n`` finished runs: 1 in 5 a cruise, every 13th deleted, durations with many ties, 3 runs per created_at."""
    rows = []
    for k in range(n):
        created = T0 + timedelta(seconds=30 * (k // 3))  # equal timestamps: the id decides
        rows.append(
            {
                "id": uuid.UUID(int=(k * 2654435761) % 2**128).hex,
                "kind": "cruise" if k % 5 == 0 else "bench",
                "status": "tripped" if k % 11 == 0 else "succeeded",
                "label": f"run {k} 5deg",
                "notes": "nominal" if k % 2 else "",
                "config": {"kind": "bench", "duration_s": 1.0},
                "seed": k,
                "code_version": "0.1.0",
                "created_at": created,
                "started_at": created,
                "finished_at": created + timedelta(seconds=1),
                "wall_duration_s": 0.5,
                "progress": 1.0,
                "summary": {},
                "events": [],
                "reason": "",
                "progress_message": "",
                "rerun_of": None,
                "signals_file": None,
                "created_by": "",
                "n_samples": 1000,
                "sim_duration_s": float(k % 7),
                "deleted_at": created if k % 13 == 0 else None,
            }
        )
    return rows


@pytest.fixture(params=["sqlite", "postgresql"])
def client(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[TestClient]:
    with backend_url(request.param) as url:
        settings = Settings(data_dir=tmp_path / "data", database_url=url, max_workers=1, warm_up=False)
        with TestClient(create_app(settings)) as c:
            yield c


def _seed(client: TestClient, n: int) -> list[dict[str, Any]]:
    rows = _rows(n)
    db = client.app.state.service.db  # type: ignore[attr-defined]
    for lo in range(0, n, 5000):
        db.write(lambda s, batch=rows[lo : lo + 5000]: s.execute(insert(RunRow), batch))
    if db.engine.dialect.name == "postgresql":
        with db.engine.connect() as conn:
            conn.execute(text("ANALYZE runs"))
            conn.commit()
    return [r for r in rows if r["deleted_at"] is None]


def _expected(rows: list[dict[str, Any]], sort: str, **where: str) -> list[str]:
    """Ids in the sort's order: (column, id) in its direction, a NULL below every value (first up, last down)."""
    column = {"created_at": "created_at", "duration": "sim_duration_s", "wall_duration": "wall_duration_s"}[sort.lstrip("-")]
    kept = [r for r in rows if all(r[k] == v for k, v in where.items())]
    key = lambda r: (r[column] is not None, r[column] if r[column] is not None else 0, r["id"])  # noqa: E731
    return [r["id"] for r in sorted(kept, key=key, reverse=sort.startswith("-"))]


def _walk(client: TestClient | httpx.Client, limit: int, **params: Any) -> list[str]:
    """Every id of the list, page by page after each page's next_cursor."""
    ids: list[str] = []
    cursor = None
    while True:
        page = client.get("/api/runs", params={**params, "limit": limit, **({"cursor": cursor} if cursor else {})}).json()
        ids += [r["id"] for r in page["items"]]
        assert page["has_more"] == (page["next_cursor"] is not None)
        if not page["has_more"]:
            return ids
        cursor = page["next_cursor"]


def test_cursor_pages_walk_the_list_in_order_and_equal_offset_pages(client: TestClient) -> None:
    rows = _seed(client, 130)
    for sort, where in (
        ("-created_at", {}),
        ("created_at", {"kind": "cruise"}),
        ("-duration", {}),
        ("duration", {"status": "tripped"}),
    ):
        expected = _expected(rows, sort, **where)
        assert _walk(client, 17, sort=sort, **where) == expected, sort
        by_offset = [
            r["id"]
            for off in range(0, len(expected), 17)
            for r in client.get("/api/runs", params={"sort": sort, "limit": 17, "offset": off, **where}).json()["items"]
        ]
        assert by_offset == expected, sort
    first = client.get("/api/runs", params={"limit": 200}).json()
    assert first["total"] == len(rows) == 120 and not first["total_capped"] and not first["has_more"]
    assert first["next_cursor"] is None


SORTS = ("created_at", "-created_at", "duration", "-duration", "wall_duration", "-wall_duration")


def _with_wall_durations(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Wall durations with NULLs (every 4th run, as unfinished runs have) and heavy ties (4 distinct values)."""
    for k, r in enumerate(rows):
        r["wall_duration_s"] = None if k % 4 == 1 else 0.25 * (k % 4)
    return rows


@pytest.mark.parametrize("sort", SORTS)
def test_every_sort_pages_by_cursor_through_ties_and_nulls(client: TestClient, sort: str) -> None:
    """Each run exactly once, in order, however the pages fall on ties, NULLs and the NULL/non-NULL boundary."""
    db = client.app.state.service.db  # type: ignore[attr-defined]
    rows = _with_wall_durations(_rows(130))
    db.write(lambda s: s.execute(insert(RunRow), rows))
    kept = [r for r in rows if r["deleted_at"] is None]
    assert sum(r["wall_duration_s"] is None for r in kept) == 30  # NULLs to page through
    for limit, where in ((7, {}), (1, {"kind": "cruise"}), (29, {"status": "succeeded"}), (200, {})):
        expected = _expected(kept, sort, **where)
        walked = _walk(client, limit, sort=sort, **where)
        assert walked == expected, (sort, limit, where)
        assert len(set(walked)) == len(walked) == len(expected)
        by_offset = [
            r["id"]
            for off in range(0, len(expected), limit)
            for r in client.get("/api/runs", params={"sort": sort, "limit": limit, "offset": off, **where}).json()["items"]
        ]
        assert by_offset == expected, (sort, limit, where)


def test_the_count_stops_at_the_cap(client: TestClient, monkeypatch: pytest.MonkeyPatch) -> None:
    rows = _seed(client, 130)
    monkeypatch.setattr(history, "LIST_COUNT_CAP", 50)
    page = client.get("/api/runs", params={"limit": 10}).json()
    assert page["total"] == 50 and page["total_capped"] and page["has_more"]
    cruise = client.get("/api/runs", params={"kind": "cruise", "limit": 10}).json()  # below the cap: exact
    assert cruise["total"] == sum(r["kind"] == "cruise" for r in rows) == 24 and not cruise["total_capped"]


def test_bad_cursors_are_422_naming_cursor(client: TestClient) -> None:
    _seed(client, 30)
    cursor = client.get("/api/runs", params={"limit": 5}).json()["next_cursor"]
    for params, words in (
        ({"cursor": "not-a-cursor"}, "not a cursor of this list"),
        ({"cursor": cursor, "offset": 5}, "either offset or cursor"),
        ({"cursor": cursor, "sort": "created_at"}, "made for sort=-created_at"),
        ({"cursor": cursor, "sort": "-wall_duration"}, "made for sort=-created_at"),
        # a cursor pages only its own list: with other filters it would page a list it never saw
        ({"cursor": cursor, "kind": "bench"}, "a list with other filters"),
        ({"cursor": cursor, "q": "x"}, "a list with other filters"),
    ):
        r = client.get("/api/runs", params=params)
        assert r.status_code == 422 and r.json()["error"]["code"] == "invalid" and r.json()["error"]["field"] == "cursor"
        assert words in r.json()["error"]["message"], r.text
    bench = client.get("/api/runs", params={"limit": 5, "kind": "bench"}).json()["next_cursor"]
    assert client.get("/api/runs", params={"limit": 5, "kind": "bench", "cursor": bench}).status_code == 200
    assert client.get("/api/runs", params={"limit": 5, "cursor": bench}).status_code == 422


def _token(*fields: Any) -> str:
    """A cursor token holding ``fields`` as :func:`server.cursor.encode_cursor` lays them out (a forged one)."""
    return base64.urlsafe_b64encode(json.dumps(list(fields)).encode()).decode().rstrip("=")


def test_tampered_cursors_are_422_never_500(client: TestClient) -> None:
    """Forged tokens a client could build by hand are refused before they reach the database.

    Before the strict decode, a naive time was a 500 (comparing naive with aware times), a lone
    surrogate in the id a 500 (UnicodeEncodeError in the driver), and NaN, 1e999, ``true`` or a NUL
    in the id were taken as sort values.
    """
    _seed(client, 12)
    page = client.get("/api/runs", params={"limit": 5}).json()
    made_for, value, run_id, made_in = json.loads(base64.urlsafe_b64decode(page["next_cursor"] + "=="))
    forged_raw = [
        base64.urlsafe_b64encode(f'["-created_at","{value}","\\ud800","{made_in}"]'.encode()).decode(),
        base64.urlsafe_b64encode(f'["-duration",NaN,"{run_id}","{made_in}"]'.encode()).decode(),
    ]
    for token, sort in (
        (_token(made_for, "2026-01-01T00:00:00+00:00", run_id + "\x00", made_in), "-created_at"),
        (_token(made_for, "2026-01-01 00:00", "a" * 41, made_in), "-created_at"),
        (_token(made_for, "yesterday", run_id, made_in), "-created_at"),
        (_token(made_for, "9999-12-31T23:59:59-23:59", run_id, made_in), "-created_at"),  # past year 9999 in UTC
        (_token(made_for, 12.5, run_id, made_in), "-created_at"),
        (_token("-duration", True, run_id, made_in), "-duration"),
        (_token("-duration", 1e308 * 10, run_id, made_in), "-duration"),
        (_token("-duration", "3", run_id, made_in), "-duration"),
        (_token("-duration", None, run_id, made_in), "-duration"),
        (_token("-duration", 3.0, 7, made_in), "-duration"),
        (_token(["-duration"], 3.0, run_id, made_in), "-duration"),
        (forged_raw[0], "-created_at"),
        (forged_raw[1], "-duration"),
    ):
        r = client.get("/api/runs", params={"cursor": token, "sort": sort})
        assert r.status_code == 422 and r.json()["error"]["field"] == "cursor", (token, r.text)
    # a naive time is taken as UTC (as created_after is), so a hand-made cursor at a time still pages
    naive = _token(made_for, value.replace("+00:00", ""), run_id, made_in)
    assert (
        client.get("/api/runs", params={"cursor": naive, "limit": 5}).json()["items"]
        == (client.get("/api/runs", params={"cursor": page["next_cursor"], "limit": 5}).json()["items"])
    )


def _statements(client: TestClient, monkeypatch: pytest.MonkeyPatch, params: dict[str, Any]) -> list[tuple[str, Any]]:
    """The SQL statements (with parameters) the list request ``params`` runs."""
    db = client.app.state.service.db  # type: ignore[attr-defined]
    seen: list[tuple[str, Any]] = []
    if db.fast is not None:
        real = db.fast.queries
        monkeypatch.setattr(db.fast, "queries", lambda stmts, **kw: (seen.extend(stmts), real(stmts, **kw))[1])
        assert client.get("/api/runs", params=params).status_code == 200
        return seen

    def spy(conn: Any, cursor: Any, statement: str, parameters: Any, context: Any, executemany: bool) -> None:
        if "FROM runs" in statement:
            seen.append((statement, parameters))

    event.listen(db.engine, "before_cursor_execute", spy)
    try:
        assert client.get("/api/runs", params=params).status_code == 200
    finally:
        event.remove(db.engine, "before_cursor_execute", spy)
    return seen


def _plans(client: TestClient, statements: list[tuple[str, Any]]) -> list[str]:
    db = client.app.state.service.db  # type: ignore[attr-defined]
    if db.fast is not None:
        with sqlite3.connect(db.fast.path) as conn:
            return ["\n".join(r[-1] for r in conn.execute(f"EXPLAIN QUERY PLAN {sql}", p)) for sql, p in statements]
    with db.engine.connect() as conn:
        return ["\n".join(r[0] for r in conn.exec_driver_sql(f"EXPLAIN {sql}", p)) for sql, p in statements]


@pytest.mark.parametrize(
    ("params", "index"),
    [
        ({"limit": 50}, "ix_runs_list_created"),
        ({"limit": 50, "kind": "cruise"}, "ix_runs_list_kind_created"),
        ({"limit": 50, "status": "tripped", "sort": "created_at"}, "ix_runs_list_status_created"),
        ({"limit": 50, "sort": "-duration"}, "ix_runs_list_duration"),
    ],
)
def test_list_statements_read_the_list_indexes(
    client: TestClient, monkeypatch: pytest.MonkeyPatch, params: dict[str, Any], index: str
) -> None:
    rows = _seed(client, 20_000)
    first = _statements(client, monkeypatch, params)  # before any cached read of the same page
    cursor = client.get("/api/runs", params=params).json()["next_cursor"]
    for statements in (first, _statements(client, monkeypatch, {**params, "cursor": cursor})):
        count_plan, page_plan = _plans(client, statements[-2:])  # a slow inline read is repeated in a thread
        assert index in page_plan, page_plan  # the page: read in order from the index, no scan, no sort
        assert "Seq Scan" not in page_plan and "SCAN runs\n" not in page_plan + "\n" and "Sort" not in page_plan
        assert "TEMP B-TREE" not in page_plan, page_plan
        assert "Limit" in count_plan or "LIMIT" in statements[-2][0], count_plan  # the count stops at the cap
    assert len(rows) > 18_000


@pytest.mark.parametrize("sort", ["wall_duration", "-wall_duration"])
def test_wall_duration_pages_read_their_index_segments(client: TestClient, monkeypatch: pytest.MonkeyPatch, sort: str) -> None:
    """Each segment (NULL rows, non-NULL rows) is a bounded read of ix_runs_list_wall_duration; only their union is sorted."""
    db = client.app.state.service.db  # type: ignore[attr-defined]
    rows = _with_wall_durations(_rows(20_000))
    for lo in range(0, len(rows), 5000):
        db.write(lambda s, batch=rows[lo : lo + 5000]: s.execute(insert(RunRow), batch))
    if db.engine.dialect.name == "postgresql":
        with db.engine.connect() as conn:
            conn.execute(text("ANALYZE runs"))
            conn.commit()
    params = {"limit": 50, "sort": sort}
    first = _statements(client, monkeypatch, params)
    page = client.get("/api/runs", params=params).json()
    inside_nulls = page["items"][-1]["wall_duration_s"] is None  # ascending: the first page ends among the NULLs
    assert inside_nulls == (sort == "wall_duration")
    for statements in (first, _statements(client, monkeypatch, {**params, "cursor": page["next_cursor"]})):
        page_plan = _plans(client, statements[-1:])[0]
        assert page_plan.count("ix_runs_list_wall_duration") == 2, page_plan  # both segments, from the index
        assert "Seq Scan" not in page_plan and "SCAN runs\n" not in page_plan + "\n", page_plan
        if db.fast is None:  # PostgreSQL: a Sort only of the union of two Limit-ed index scans
            sort_at = page_plan.find("Sort")
            assert sort_at < page_plan.find("Append") and page_plan.count("Limit") == 3 and page_plan.count("Sort  ") == 1, (
                page_plan
            )


def test_text_search_reads_the_trigram_indexes_on_postgresql(client: TestClient, monkeypatch: pytest.MonkeyPatch) -> None:
    db = client.app.state.service.db  # type: ignore[attr-defined]
    if db.fast is not None:
        pytest.skip("SQLite has no trigram index: its LIKE scan is the documented fallback")
    rows = _seed(client, 20_000)
    with db.engine.connect() as conn:  # one distinctive word, as a person searches: its trigrams are rare
        conn.execute(text("UPDATE runs SET label = 'Cayenne warm-up' WHERE seed = 1234"))
        conn.execute(text("ANALYZE runs"))
        conn.commit()
    page = client.get("/api/runs", params={"q": "CAYENNE", "limit": 50}).json()
    assert [r["label"] for r in page["items"]] == ["Cayenne warm-up"] and page["total"] == 1  # case-insensitive, as before
    assert len(rows) > 18_000
    count_plan, page_plan = _plans(client, _statements(client, monkeypatch, {"q": "cayenne"})[-2:])
    for plan in (count_plan, page_plan):
        assert "ix_runs_label_trgm" in plan and "ix_runs_notes_trgm" in plan and "Seq Scan" not in plan, plan


def _analysed(client: TestClient, sql: str, params: Any) -> str:
    db = client.app.state.service.db  # type: ignore[attr-defined]
    with db.engine.connect() as conn:
        return "\n".join(r[0] for r in conn.exec_driver_sql(f"EXPLAIN ANALYZE {sql}", params))


def _rows_removed(plan: str) -> int:
    return sum(int(line.rsplit(":", 1)[1]) for line in plan.splitlines() if "Rows Removed by Filter" in line)


@pytest.mark.parametrize("sort", ["-created_at", "wall_duration"])
def test_text_search_pages_are_exact_and_their_work_bounded(
    client: TestClient, monkeypatch: pytest.MonkeyPatch, sort: str
) -> None:
    """Searches of 20 000 runs: matches all old ("RUN 3": 3, 30..39, .., 3000..3999) and matching every run.

    Oracle: the pages equal the Python filter of the seeded rows in the sort's order (walked by cursor).  On
    PostgreSQL, EXPLAIN ANALYZE of the page statements the server issued, with the count's cap above the old
    search's 1026 matches (so they count as few): the trigram index answers and the statement drops no more rows
    than the cap (the planner's own choice, an ordered index scan filtering the label, dropped 16 000 here); for a
    search matching every run (over the cap) the planner's ordered scan answers alone and drops nothing.
    """
    monkeypatch.setattr(history, "LIST_COUNT_CAP", 2000)
    db = client.app.state.service.db  # type: ignore[attr-defined]
    rows = _with_wall_durations(_rows(20_000))
    for lo in range(0, len(rows), 5000):
        db.write(lambda s, batch=rows[lo : lo + 5000]: s.execute(insert(RunRow), batch))
    if db.engine.dialect.name == "postgresql":
        with db.engine.connect() as conn:
            conn.execute(text("ANALYZE runs"))
            conn.commit()
    kept = [r for r in rows if r["deleted_at"] is None]
    for q, n_matches in (("RUN 3", 1026), ("5deg", len(kept))):
        expected = _expected([r for r in kept if q.lower() in r["label"].lower() or q.lower() in r["notes"]], sort)
        assert len(expected) == n_matches
        first = client.get("/api/runs", params={"q": q, "sort": sort, "limit": 50}).json()
        assert [r["id"] for r in first["items"]] == expected[:50] and first["total"] == min(n_matches, 2000), q
        if q != "5deg":
            assert _walk(client, 40, q=q, sort=sort) == expected
        if db.fast is not None:
            continue  # SQLite: no trigram index, the LIKE scan is the documented fallback
        pages = [st for st in _statements(client, monkeypatch, {"q": q, "sort": sort, "limit": 49}) if "count(" not in st[0]]
        plans = [_analysed(client, sql, p) for sql, p in pages]
        if q == "RUN 3":
            assert len(plans) == 1 and "ix_runs_label_trgm" in plans[0] and "Seq Scan" not in plans[0], plans
            assert _rows_removed(plans[0]) <= history.LIST_COUNT_CAP, plans  # the matches (a CTE), not the history
        elif q == "5deg":
            assert len(plans) == 1 and _rows_removed(plans[0]) == 0, plans


def test_a_real_server_on_postgresql_pages_the_history_by_cursor(tmp_path: Path) -> None:
    with backend_url("postgresql") as url:
        db = Database(url)  # migrates the empty database
        rows = _rows(3000)
        db.write(lambda s: s.execute(insert(RunRow), rows))
        db.dispose()
        kept = [r for r in rows if r["deleted_at"] is None]
        env = {"ENGINEBENCH_DATABASE_URL": url, "ENGINEBENCH_WARM_UP": "false", "ENGINEBENCH_MAX_WORKERS": "1"}
        proc, base = start_server(tmp_path / "data", env=env, wait_for_workers=False)
        try:
            with httpx.Client(base_url=base, timeout=30) as c:
                assert _walk(c, 500, sort="-created_at") == _expected(kept, "-created_at")
                assert _walk(c, 500, sort="duration", kind="cruise") == _expected(kept, "duration", kind="cruise")
                first = c.get("/api/runs", params={"limit": 1}).json()
                assert len(kept) == 2769 and first["total"] == 1000 and first["total_capped"] and first["has_more"]
                cruise = c.get("/api/runs", params={"limit": 1, "kind": "cruise"}).json()  # below the cap: exact
                assert cruise["total"] == sum(r["kind"] == "cruise" for r in kept) and not cruise["total_capped"]
        finally:
            stop_server(proc)


def test_list_items_and_the_run_say_which_runs_succeeded_with_warnings(client: TestClient) -> None:
    """``has_warnings`` on every list item and run: a succeeded run whose reason is its warnings headline.

    Oracle: the seeded rows' own status and reason (engine_core's warnings_reason writes that reason).
    """
    from engine_core.runs import warnings_reason

    rows = _seed(client, 12)
    warned = {rows[2]["id"], rows[5]["id"]}
    reason = warnings_reason(["GS PID + DOB: 6 of 15 checked loops above the stated bound Ms <= 2.50"])
    db = client.app.state.service.db  # type: ignore[attr-defined]
    for rid in warned:  # succeeded with warnings; one more is a failed run with a reason, one a live session's end
        db.write(
            lambda s, rid=rid: s.execute(
                text("UPDATE runs SET status='succeeded', reason=:r WHERE id=:i"), {"r": reason, "i": rid}
            )
        )
    db.write(
        lambda s: s.execute(text("UPDATE runs SET status='failed', reason=:r WHERE id=:i"), {"r": reason, "i": rows[7]["id"]})
    )
    db.write(
        lambda s: s.execute(
            text("UPDATE runs SET status='succeeded', reason='reached the session limit of 60 s' WHERE id=:i"),
            {"i": rows[8]["id"]},
        )
    )
    items = client.get("/api/runs", params={"limit": 50}).json()["items"]
    assert {r["id"] for r in items if r["has_warnings"]} == warned
    one = client.get(f"/api/runs/{rows[2]['id']}").json()
    assert one["has_warnings"] is True and one["reason"] == reason
    assert client.get(f"/api/runs/{rows[7]['id']}").json()["has_warnings"] is False
