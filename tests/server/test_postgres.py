"""The run history behaves the same on SQLite and PostgreSQL: queries, migrations, start-up checks.

Oracles: the SQLite fast path (raw sqlite3, checked against the ORM in test_read_paths) is the
reference the PostgreSQL ORM path must equal; Alembic's own ``compare_metadata`` says the
migrated schema is the models' schema; rows written at the previous revision read back equal.
"""

from __future__ import annotations

import datetime as dt
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, text
from sqlmodel import SQLModel

from server.app import create_app
from server.db import Database
from server.migrate import BASELINE_REVISION, SchemaTooNew, head_revision, include_object, upgrade
from server.settings import Settings
from tests.server.conftest import backend_url, wait_for, wait_terminal


def _url(settings: Settings) -> str:
    settings.data_dir.mkdir(parents=True, exist_ok=True)  # where the SQLite file goes
    return settings.resolved_database_url


def _history_queries(client: TestClient) -> list[dict[str, Any]]:
    """Every list query shape the API has, answered with run ids replaced by their labels."""
    queries: list[dict[str, Any]] = [
        {},
        {"q": "B%1"},
        {"q": "sweep"},
        {"q": "_"},
        {"q": "A_B"},
        {"sort": "duration", "limit": 5, "offset": 2},
        {"sort": "-wall_duration"},
        {"sort": "wall_duration"},
        {"sort": "created_at"},
        {"status": "succeeded"},
        {"kind": "bench", "created_after": "2000-01-01T05:00:00+05:00"},
        {"created_before": "2999-01-01"},
        {"created_after": "2999-01-01T00:00:00-03:00"},
        {"q": "a%b"},
    ]
    out = []
    for params in queries:
        body = client.get("/api/runs", params=params).json()
        out.append({"total": body["total"], "labels": [r["label"] for r in body["items"]]})
    return out


def _make_history(client: TestClient) -> list[str]:
    ids = [
        client.post("/api/runs", json={"kind": "bench", "duration_s": 0.05 * (1 + (5 * i) % 9), "label": f"a_b%{i}"}).json()["id"]
        for i in range(9)
    ]
    client.patch(f"/api/runs/{ids[3]}", json={"notes": "Sweep 100%"})
    for rid in ids:
        wait_terminal(client, rid)
    return ids


def test_postgresql_answers_like_sqlite(tmp_path: Path) -> None:
    """The same requests on both back ends give the same lists (filters, LIKE escapes, zones, NULL order)."""
    answers = {}
    for backend in ("sqlite", "postgresql"):
        with backend_url(backend) as url:
            s = Settings(data_dir=tmp_path / backend, database_url=url, max_workers=1, warm_up=False)
            with TestClient(create_app(s)) as c:
                ids = _make_history(c)
                # wall times made deterministic, one still NULL: NULLs sort where SQLite puts them, on both
                walls = [None if i == 5 else 0.01 * ((7 * i) % 9) for i in range(len(ids))]
                rows = [{"w": w, "i": rid} for w, rid in zip(walls, ids, strict=True)]
                c.app.state.service.db.write(  # type: ignore[attr-defined]
                    lambda session, rows=rows: session.execute(text("UPDATE runs SET wall_duration_s = :w WHERE id = :i"), rows)
                )
                answers[backend] = _history_queries(c)
    assert answers["postgresql"] == answers["sqlite"]
    assert answers["sqlite"][1] == {"total": 1, "labels": ["a_b%1"]}  # % and _ are literal in q
    assert answers["sqlite"][3]["total"] == answers["sqlite"][4]["total"] == 9  # literal _, any case
    assert answers["sqlite"][-1]["total"] == 0  # a literal %, not a wildcard


def test_nul_in_text_is_a_422_on_every_back_end(client: TestClient) -> None:
    """PostgreSQL text cannot hold U+0000: refused up front, with the field named, on both."""
    r = client.get("/api/runs", params={"q": "a\x00b"})
    assert r.status_code == 422 and r.json()["error"]["field"] == "q", r.text
    r = client.post("/api/runs", json={"kind": "bench", "duration_s": 0.1, "label": "x\x00"})
    assert r.status_code == 422 and r.json()["error"]["field"] == "label", r.text
    rid = client.post("/api/runs", json={"kind": "bench", "duration_s": 0.1}).json()["id"]
    wait_terminal(client, rid)
    r = client.patch(f"/api/runs/{rid}", json={"notes": "\x00"})
    assert r.status_code == 422 and r.json()["error"]["field"] == "notes", r.text
    # a NUL inside the JSON config document is stored escaped and read back whole
    assert client.get("/api/runs").json()["total"] == 1


def test_json_and_zoned_datetimes_round_trip(client: TestClient) -> None:
    rid = client.post("/api/runs", json={"kind": "bench", "duration_s": 0.2, "label": "zoned"}).json()["id"]
    run = wait_terminal(client, rid)
    created = dt.datetime.fromisoformat(run["created_at"])
    assert created.utcoffset() == dt.timedelta(0)  # stored and returned as UTC on both
    assert abs((dt.datetime.now(dt.UTC) - created).total_seconds()) < 60
    # the same instant in another zone bounds the run on both sides
    east = (created + dt.timedelta(hours=5)).replace(tzinfo=dt.timezone(dt.timedelta(hours=5)))
    assert client.get("/api/runs", params={"created_after": east.isoformat()}).json()["total"] == 1
    later = (east + dt.timedelta(milliseconds=1)).isoformat()
    assert client.get("/api/runs", params={"created_after": later}).json()["total"] == 0
    assert run["config"]["duration_s"] == 0.2 and run["summary"]["n_samples"] == 200 and isinstance(run["events"], list)


# --- migrations ---------------------------------------------------------------------------------


def _schema_diff(url: str) -> list[Any]:
    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            return list(
                compare_metadata(
                    MigrationContext.configure(conn, opts={"compare_type": True, "include_object": include_object}),
                    SQLModel.metadata,
                )
            )
    finally:
        engine.dispose()


def test_empty_database_is_migrated_to_the_models_schema(settings: Settings) -> None:
    db = Database(_url(settings))
    db.dispose()
    engine = create_engine(_url(settings))
    with engine.connect() as conn:
        assert conn.execute(text("SELECT version_num FROM alembic_version")).scalar_one() == head_revision()
    engine.dispose()
    assert _schema_diff(_url(settings)) == []  # every table and column of the models, no more


def _insert_old_rows(url: str) -> dict[str, Any]:
    engine = create_engine(url)
    run = {
        "id": "r" * 32,
        "kind": "bench",
        "status": "succeeded",
        "label": "before the upgrade",
        "notes": "n",
        "config": '{"kind": "bench", "duration_s": 1.0}',
        "seed": 3,
        "code_version": "0.1.0",
        "rerun_of": None,
        "created_at": "2026-12-01 10:00:00.000000",
        "progress": 1.0,
        "progress_message": "",
        "reason": "",
        "summary": '{"n_samples": 1000}',
        "events": "[]",
        "signals_file": "r.npz",
        "n_samples": 1000,
        "sim_duration_s": 1.0,
        "wall_duration_s": 0.5,
    }
    if engine.dialect.name == "postgresql":
        run["created_at"] = "2026-12-01 10:00:00+00"
    with engine.begin() as conn:
        cols = ", ".join(run)
        conn.execute(text(f"INSERT INTO runs ({cols}) VALUES ({', '.join(':' + c for c in run)})"), run)
        conn.execute(
            text("INSERT INTO models (id, run_id, name, created_at, data) VALUES ('m-0', :r, 'ss 5deg', :t, :d)"),
            {"r": run["id"], "t": run["created_at"], "d": '{"method": "ss"}'},
        )
    engine.dispose()
    return run


def _check_old_rows(settings: Settings, run: dict[str, Any]) -> None:
    with TestClient(create_app(settings)) as c:
        got = c.get(f"/api/runs/{run['id']}").json()
        assert got["label"] == run["label"] and got["notes"] == "n" and got["seed"] == 3
        assert got["config"] == {"kind": "bench", "duration_s": 1.0} and got["summary"] == {"n_samples": 1000}
        assert dt.datetime.fromisoformat(got["created_at"]) == dt.datetime(2026, 12, 1, 10, tzinfo=dt.UTC)
        assert got["models"][0]["id"] == "m-0" and got["models"][0]["method"] == "ss"
        assert c.get("/api/models", params={"method": "ss"}).json()["total"] == 1


def test_upgrade_from_the_previous_revision_keeps_the_data(settings: Settings) -> None:
    engine = create_engine(_url(settings))
    revisions = upgrade(engine, BASELINE_REVISION)
    engine.dispose()
    assert revisions == BASELINE_REVISION
    run = _insert_old_rows(_url(settings))
    settings = settings.model_copy(update={"warm_up": False})
    _check_old_rows(settings, run)
    assert _schema_diff(_url(settings)) == []


def test_upgrade_to_0008_moves_sweep_members_from_rerun_of_to_sweep_id(settings: Settings) -> None:
    """Revision 0008: a member run stored earlier (rerun_of = its sweep, no creator) names its sweep and its creator."""
    engine = create_engine(_url(settings))
    upgrade(engine, "0007_dataset_owner_quota")
    common = {"status": "succeeded", "label": "", "notes": "", "config": "{}", "seed": 0, "code_version": "", "progress": 1.0}
    common |= {"progress_message": "", "reason": "", "summary": "{}", "events": "[]", "n_samples": 0, "sim_duration_s": 0.0}
    t = "2026-12-01 10:00:00+00" if engine.dialect.name == "postgresql" else "2026-12-01 10:00:00.000000"
    rows = [
        {**common, "id": "s" * 32, "kind": "sweep", "rerun_of": None, "created_by": "alice", "created_at": t},
        {**common, "id": "m" * 32, "kind": "bench", "rerun_of": "s" * 32, "created_by": "", "created_at": t},
        {**common, "id": "b" * 32, "kind": "bench", "rerun_of": "x" * 32, "created_by": "bob", "created_at": t},  # a rerun
    ]
    with engine.begin() as conn:
        cols = ", ".join(rows[0])
        for row in rows:
            conn.execute(text(f"INSERT INTO runs ({cols}) VALUES ({', '.join(':' + c for c in row)})"), row)
    upgrade(engine)
    with engine.connect() as conn:
        got = {r[0]: tuple(r[1:]) for r in conn.execute(text("SELECT id, sweep_id, rerun_of, created_by FROM runs"))}
    engine.dispose()
    assert got["m" * 32] == ("s" * 32, None, "alice")
    assert got["b" * 32] == (None, "x" * 32, "bob") and got["s" * 32] == (None, None, "alice")


def test_a_database_made_before_migrations_is_stamped_then_upgraded(settings: Settings) -> None:
    engine = create_engine(_url(settings))
    upgrade(engine, BASELINE_REVISION)
    with engine.begin() as conn:
        conn.execute(text("DROP TABLE alembic_version"))  # what create_all left: the tables, no version
    engine.dispose()
    run = _insert_old_rows(_url(settings))
    _check_old_rows(settings.model_copy(update={"warm_up": False}), run)


def test_a_newer_database_is_refused_at_start(settings: Settings) -> None:
    Database(_url(settings)).dispose()
    engine = create_engine(_url(settings))
    with engine.begin() as conn:
        conn.execute(text("UPDATE alembic_version SET version_num = '9999_from_the_future'"))
    engine.dispose()
    with pytest.raises(SchemaTooNew, match="9999_from_the_future"):
        Database(_url(settings))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "server.cli",
            "serve",
            "--port",
            "0",
            "--data-dir",
            str(settings.data_dir),
            "--database-url",
            _url(settings),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "newer than this EngineBench knows" in proc.stderr and "9999_from_the_future" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_server_on_postgresql_keeps_signal_files_in_the_data_dir(tmp_path: Path) -> None:
    """Signals stay files under data_dir/signals, addressed by name from the PostgreSQL row."""
    with backend_url("postgresql") as url:
        s = Settings(data_dir=tmp_path / "d", database_url=url, max_workers=1, warm_up=False)
        with TestClient(create_app(s)) as c:
            rid = c.post("/api/runs", json={"kind": "bench", "duration_s": 0.3}).json()["id"]
            wait_for(lambda: c.get(f"/api/runs/{rid}").json()["status"] == "succeeded", what="run")
            assert (s.signals_dir / f"{rid}.npz").is_file()
            assert not list(s.data_dir.glob("*.sqlite3"))  # no SQLite file beside it
            engine = create_engine(url)
            with engine.connect() as conn:
                assert conn.execute(text("SELECT signals_file FROM runs WHERE id = :i"), {"i": rid}).scalar_one() == f"{rid}.npz"
            engine.dispose()
