"""Two ``uvicorn`` server replicas on one PostgreSQL database and one data directory act as one service.

Real processes on 127.0.0.1: runs posted to one replica are claimed by exactly one of them
(``FOR UPDATE SKIP LOCKED``, woken by ``LISTEN/NOTIFY``), listed, read and exported from either,
cancelled from the replica that does not run them; a live session is controlled through the
replica that does not run it (requests forwarded to its owner and answered from there, a silent
owner a 504 naming it); a SIGKILLed replica's run becomes ``interrupted`` through the survivor's
heartbeat check.
"""

from __future__ import annotations

import json
import os
import signal
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import httpx
import pytest
from sqlalchemy import create_engine, text
from websockets.sync.client import connect

from server.testing import start_server, stop_server
from tests.server.conftest import backend_url, wait_for, wait_terminal
from tests.server.test_subprocess_server import collect, ws_url


@pytest.fixture(scope="module")
def replicas(tmp_path_factory: pytest.TempPathFactory, dask_cluster: str) -> Iterator[tuple[list[httpx.Client], str, list[Any]]]:
    """The cluster topology with processes: two servers on one PostgreSQL database and one data dir,
    sweeps on a Dask scheduler with two workers (module-wide; the last test kills a server)."""
    tmp_path = tmp_path_factory.mktemp("replicas")
    with backend_url("postgresql") as url:
        env = {
            "ENGINEBENCH_DATABASE_URL": url,
            "ENGINEBENCH_MAX_WORKERS": "1",
            "ENGINEBENCH_JOB_MAX_REALTIME_FACTOR": "20",
            "ENGINEBENCH_REPLICA_HEARTBEAT_S": "0.5",
            "ENGINEBENCH_REPLICA_DEAD_AFTER_S": "3",
            "ENGINEBENCH_REPLICA_FORWARD_TIMEOUT_S": "2",
            "ENGINEBENCH_DASK_SCHEDULER": dask_cluster,
        }
        procs = []
        try:
            for _ in range(2):
                procs.append(start_server(tmp_path / "data", env=env)[0])
            bases = [f"http://127.0.0.1:{p.args[p.args.index('--port') + 1]}" for p in procs]  # type: ignore[union-attr, index]
            clients = [httpx.Client(base_url=b, timeout=10) for b in bases]
            yield clients, url, procs
            for c in clients:
                c.close()
        finally:
            for p in procs:
                stop_server(p)


def _owners(url: str, ids: list[str]) -> dict[str, str | None]:
    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            rows = conn.execute(text("SELECT id, replica_id FROM runs WHERE id = ANY(:i)"), {"i": ids}).all()
            return {r[0]: r[1] for r in rows}
    finally:
        engine.dispose()


def _index_of_owner(url: str, run_id: str, procs: list[Any]) -> int:
    """Which of the two server processes runs ``run_id`` (replica id -> pid -> process)."""
    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            pid = conn.execute(
                text("SELECT r.pid FROM runs JOIN replicas r ON r.id = runs.replica_id WHERE runs.id = :i"), {"i": run_id}
            ).scalar_one()
    finally:
        engine.dispose()
    return next(i for i, p in enumerate(procs) if p.pid == pid)


def test_runs_are_claimed_once_and_served_by_both(replicas: tuple[list[httpx.Client], str, list[Any]]) -> None:
    (a, b), url, _ = replicas
    # 10 s paced at 20x: 0.5 s each, one worker per replica, so both replicas must take some
    ids = [a.post("/api/runs", json={"kind": "bench", "duration_s": 10.0, "label": f"r{i}"}).json()["id"] for i in range(6)]
    for rid in ids:
        assert wait_terminal(b, rid)["status"] == "succeeded"
    owners = _owners(url, ids)
    assert all(owners[r] for r in ids) and len(set(owners.values())) == 2  # each claimed by one, both claimed
    listed = {r["id"] for r in b.get("/api/runs", params={"limit": 100}).json()["items"]}
    assert set(ids) <= listed and {r["id"] for r in a.get("/api/runs", params={"limit": 100}).json()["items"]} == listed
    csv_a, csv_b = a.get(f"/api/runs/{ids[0]}/export.csv"), b.get(f"/api/runs/{ids[0]}/export.csv")
    assert csv_a.status_code == csv_b.status_code == 200 and csv_a.content == csv_b.content
    assert len(csv_a.text.splitlines()) == 10_001  # header + 10 s at 1 kHz, from the shared data dir


def test_cancel_from_the_replica_that_does_not_run_it(replicas: tuple[list[httpx.Client], str, list[Any]]) -> None:
    clients, url, procs = replicas
    rid = clients[0].post("/api/runs", json={"kind": "bench", "duration_s": 120.0}).json()["id"]  # 6 s at 20x
    wait_for(lambda: clients[0].get(f"/api/runs/{rid}").json()["status"] == "running", what="the run to start")
    other = clients[1 - _index_of_owner(url, rid, procs)]
    r = other.post(f"/api/runs/{rid}/cancel")
    assert r.status_code == 202, r.text
    run = wait_terminal(clients[0], rid)
    assert run["status"] == "cancelled" and run["progress"] < 1.0


def test_stream_and_live_session_watched_and_estopped_from_the_other_replica(
    replicas: tuple[list[httpx.Client], str, list[Any]],
) -> None:
    clients, url, procs = replicas
    # a batch run posted to one replica, streamed from each: frames come through whichever runs it
    rid = clients[0].post("/api/runs", json={"kind": "bench", "duration_s": 40.0}).json()["id"]  # 2 s at 20x
    with ThreadPoolExecutor(2) as pool:  # both watchers at once
        streams = list(pool.map(lambda c: collect(str(c.base_url), rid, query="channels=speed_rpm", timeout_s=30), clients))
    for msgs in streams:
        frames = [m for m in msgs if m["type"] == "frame"]
        assert msgs[-1] == {"type": "end", "status": "succeeded"} and len(frames) >= 5
        assert frames[-1]["t"][-1] > 30.0  # the frames reached the end of the run
    # a live session started on one replica: watched on the other, which presses the emergency stop
    live_id = clients[0].post("/api/runs", json={"kind": "live", "max_duration_s": 120.0}).json()["id"]
    wait_for(lambda: clients[0].get(f"/api/runs/{live_id}").json()["status"] == "running", what="the session")
    watcher = clients[1 - _index_of_owner(url, live_id, procs)]
    with connect(ws_url(str(watcher.base_url), live_id, "channels=speed_rpm"), open_timeout=10) as ws:
        msgs: list[dict[str, Any]] = []
        while not any(m["type"] == "frame" for m in msgs):
            msgs.append(json.loads(ws.recv(timeout=10)))
        r = watcher.post(f"/api/runs/{live_id}/estop")
        assert r.status_code == 202, r.text
        # the e-stop puts the session in its safe state (it stays open until stopped): its event reaches this watcher
        while not (msgs[-1]["type"] == "event" and msgs[-1]["kind"] == "emergency_stop"):
            msgs.append(json.loads(ws.recv(timeout=10)))
        assert watcher.post(f"/api/runs/{live_id}/cancel").status_code == 202  # forwarded to the owner too
        while msgs[-1]["type"] != "end":
            msgs.append(json.loads(ws.recv(timeout=10)))
    run = wait_terminal(watcher, live_id)
    assert msgs[-1] == {"type": "end", "status": run["status"]}


def test_a_live_session_is_operated_through_the_replica_that_does_not_run_it(
    replicas: tuple[list[httpx.Client], str, list[Any]],
) -> None:
    clients, url, procs = replicas
    rid = clients[0].post("/api/runs", json={"kind": "live", "max_duration_s": 120.0, "safe_state": {"tail_s": 0.5}}).json()["id"]
    wait_for(lambda: clients[0].get(f"/api/runs/{rid}").json()["status"] == "running", what="the session")
    k = _index_of_owner(url, rid, procs)
    owner, other = clients[k], clients[1 - k]
    lease = other.post(f"/api/runs/{rid}/lease")
    assert lease.status_code == 200 and lease.json()["holder"] == "local", lease.text
    hdr = {"X-Lease-Token": lease.json()["token"]}
    # the lease lives at the owner: its own clients are refused with the same error as the forwarded refusal
    here, there = owner.post(f"/api/runs/{rid}/lease"), other.post(f"/api/runs/{rid}/lease")
    assert here.status_code == there.status_code == 409 and here.json() == there.json()
    assert there.json()["error"]["field"] == "X-Lease-Token" and "holds the control lease" in there.json()["error"]["message"]
    assert other.post(f"/api/runs/{rid}/lease", headers=hdr).json()["token"] == hdr["X-Lease-Token"]  # renewed
    cmd = other.post(f"/api/runs/{rid}/commands", json={"throttle_deg": 12.5, "setpoint_rpm": 2400}, headers=hdr)
    assert cmd.status_code == 200 and cmd.json()["throttle_deg"] == 12.5 and cmd.json()["setpoint_rpm"] == 2400, cmd.text
    # the owner's checks answer through the other replica: the rig limit (422) and the state machine (409)
    beyond = other.post(f"/api/runs/{rid}/commands", json={"setpoint_rpm": 7000}, headers=hdr)
    assert beyond.status_code == 422 and beyond.json()["error"] == {
        "status": 422,
        "code": "invalid",
        "field": "setpoint_rpm",
        "message": owner.post(f"/api/runs/{rid}/commands", json={"setpoint_rpm": 7000}, headers=hdr).json()["error"]["message"],
    }
    refused = other.post(f"/api/runs/{rid}/reset", json={"acknowledge": True}, headers=hdr)
    assert refused.status_code == 409 and refused.json()["error"]["field"] == "state", refused.text
    # the state read through either replica is the owner's session, advancing in time
    first = other.get(f"/api/runs/{rid}/live").json()
    assert first["state"] == "running" and first["lease_held"] and first["demand"]["throttle_deg"] == 12.5
    wait_for(lambda: other.get(f"/api/runs/{rid}/live").json()["time_s"] > first["time_s"] + 0.2, what="time advancing")
    ramps = other.put(f"/api/runs/{rid}/ramps", json={"speed_rpm_per_s": 500.0}, headers=hdr)
    assert ramps.status_code == 200 and ramps.json()["ramps"]["speed_rpm_per_s"] == 500.0, ramps.text
    paused = other.post(f"/api/runs/{rid}/pause", headers=hdr)  # forwarded: the owner's refusal, as it gave it
    assert paused.status_code == 409 and paused.json()["error"]["field"] == "sequence", paused.text
    resumed = other.post(f"/api/runs/{rid}/resume", headers=hdr)  # as pause: no sequence, nothing to resume
    assert resumed.status_code == 409 and resumed.json()["error"]["field"] == "sequence", resumed.text
    # e-stop and reset through the other replica, then a normal stop with the lease
    assert other.post(f"/api/runs/{rid}/estop").json() == {"id": rid, "status": "e_stopped"}
    assert owner.get(f"/api/runs/{rid}/live").json()["state"] == "safe"
    wait_for(lambda: other.get(f"/api/runs/{rid}/live").json()["tail_done"], timeout_s=10, what="the coast-down tail")
    back = other.post(f"/api/runs/{rid}/reset", json={"acknowledge": True}, headers=hdr)
    assert back.status_code == 200 and back.json()["state"] == "running", back.text
    assert other.post(f"/api/runs/{rid}/stop", headers=hdr).json() == {"id": rid, "status": "stopping"}
    run = wait_terminal(other, rid)
    assert run["status"] == "stopped"
    log = [a["action"] for a in run["summary"]["action_log"]]
    assert log[0] == "command" and log[-2:] == ["estop", "reset"], log  # what the other replica sent, done at the owner
    states = [t["to_state"] for t in run["summary"]["transitions"]]
    assert states == ["running", "e_stopped", "safe", "running", "ended"], states  # the refused pause left none
    ended = other.post(f"/api/runs/{rid}/commands", json={"throttle_deg": 5}, headers=hdr)  # no longer forwarded
    assert ended.status_code == 409 and ended.json()["error"]["field"] == "status"


def test_a_silent_owner_is_a_504_naming_it(replicas: tuple[list[httpx.Client], str, list[Any]]) -> None:
    clients, url, procs = replicas
    rid = clients[0].post("/api/runs", json={"kind": "live", "max_duration_s": 120.0}).json()["id"]
    wait_for(lambda: clients[0].get(f"/api/runs/{rid}").json()["status"] == "running", what="the session")
    k = _index_of_owner(url, rid, procs)
    engine = create_engine(url)
    ghost = "0" * 31 + "9"
    try:
        with engine.begin() as conn:  # a registered replica that never answers (its heartbeat is not due for an hour)
            conn.execute(
                text(
                    "INSERT INTO replicas (id, host, pid, started_at, heartbeat_at) VALUES (:i, 'ghost-host', 4242, now(), now() + interval '1 hour')"
                ),
                {"i": ghost},
            )
            conn.execute(text("UPDATE runs SET replica_id = :g WHERE id = :i"), {"g": ghost, "i": rid})
        t0 = time.monotonic()
        r = clients[1 - k].post(f"/api/runs/{rid}/lease")
        waited_s = time.monotonic() - t0
        assert r.status_code == 504 and r.json()["error"]["code"] == "replica_timeout" and r.json()["error"]["field"] == "id"
        assert "ghost-host, pid 4242" in r.json()["error"]["message"] and "within 2 s" in r.json()["error"]["message"]
        assert waited_s >= 2.0  # the timeout ENGINEBENCH_REPLICA_FORWARD_TIMEOUT_S, not a refusal
    finally:
        with engine.begin() as conn:
            conn.execute(
                text("UPDATE runs SET replica_id = (SELECT id FROM replicas WHERE pid = :p) WHERE id = :i"),
                {"p": procs[k].pid, "i": rid},
            )
            conn.execute(text("DELETE FROM replicas WHERE id = :g"), {"g": ghost})
        engine.dispose()
    assert clients[1 - k].post(f"/api/runs/{rid}/cancel").json() == {"id": rid, "status": "cancelling"}  # the owner answers again
    assert wait_terminal(clients[k], rid)["status"] == "cancelled"


def test_a_sweep_posted_to_one_replica_runs_on_dask_and_is_watched_from_the_other(
    replicas: tuple[list[httpx.Client], str, list[Any]],
) -> None:
    (a, b), _, _ = replicas
    doc = {
        "kind": "sweep",
        "base": {"kind": "bench", "duration_s": 20.0, "throttle": {"type": "constant", "value_deg": 5.0}},
        "monte_carlo": {
            "samples": 12,
            "distributions": {"plant.shaft.inertia_kgm2": {"type": "uniform", "low": 0.1, "high": 0.3}},
        },
        "seed": 3,
        "batch_size": 2,
    }
    rid = a.post("/api/runs", json=doc).json()["id"]
    msgs = collect(str(b.base_url), rid, timeout_s=60)  # progress and end reach the other replica's stream
    assert msgs[-1] == {"type": "end", "status": "succeeded"}
    run = wait_terminal(b, rid)
    assert run["summary"]["executor"] == "dask" and run["summary"]["by_status"] == {"succeeded": 12}
    members = b.get(f"/api/runs/{rid}/members").json()["items"]
    assert [m["inputs"] for m in members] == [
        {"plant.shaft.inertia_kgm2": pytest.approx(v)}
        for v in [m2["inputs"]["plant.shaft.inertia_kgm2"] for m2 in a.get(f"/api/runs/{rid}/members").json()["items"]]
    ]
    assert all(0.1 <= m["inputs"]["plant.shaft.inertia_kgm2"] <= 0.3 and m["metrics"]["n_samples"] == 20_000 for m in members)


def test_a_killed_replica_leaves_its_run_interrupted(replicas: tuple[list[httpx.Client], str, list[Any]]) -> None:
    clients, url, procs = replicas
    rid = clients[0].post("/api/runs", json={"kind": "bench", "duration_s": 120.0}).json()["id"]
    wait_for(lambda: clients[0].get(f"/api/runs/{rid}").json()["status"] == "running", what="the run to start")
    k = _index_of_owner(url, rid, procs)
    os.killpg(procs[k].pid, signal.SIGKILL)  # no shutdown, no goodbye: only its heartbeat stops
    run = wait_terminal(clients[1 - k], rid, timeout_s=20)
    assert run["status"] == "interrupted" and "stopped while it was running" in run["reason"], run["reason"]
