"""The REST contract an automation client relies on, over real HTTP (a uvicorn server in a subprocess).

Each test is one finding of the automation review: idempotent session actions, pause only with a
sequence, sweep members attributed to their sweep, rerun and from-run answering ``Location``, unknown
query parameters refused, published enums, one wrong-kind rule, strict live numbers, steps within the
run, a keyset cursor on the models, and a stream whose every message type and event kind is documented.
Oracles are the documented rules themselves (exact status codes, fields and bodies); no tolerances.
"""

from __future__ import annotations

import json
import re
import time
from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path
from typing import Any, get_args

import httpx
import pytest
from sqlmodel import Session, create_engine
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from engine_core import RUN_KINDS
from server.db import ModelRow, utcnow
from server.schemas import RunStatusName
from server.settings import Settings
from server.stream_messages import STREAM_EVENT_KINDS, STREAM_MESSAGES
from server.testing import start_server, stop_server
from tests.server.conftest import wait_for, wait_terminal

REPO = Path(__file__).resolve().parents[2]
LIVE = {"kind": "live", "realtime_factor": 1.0, "max_duration_s": 600.0}
HOLD = {"label": "hold", "dyno_mode": "speed", "setpoint_rpm": 2000, "throttle_deg": 5, "dwell_s": 600}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Path]]:
    """A real server on SQLite (batch jobs paced at 20x real time); its base URL and data dir."""
    data = tmp_path_factory.mktemp("contract-data")
    proc, base_url = start_server(data, env={"ENGINEBENCH_JOB_MAX_REALTIME_FACTOR": "20", "ENGINEBENCH_LIVE_LEASE_S": "30"})
    try:
        yield base_url, data
    finally:
        stop_server(proc)


@pytest.fixture
def http(server: tuple[str, Path]) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server[0], timeout=30) as c:
        yield c


def _error(r: httpx.Response, status: int) -> dict[str, Any]:
    assert r.status_code == status, r.text
    err: dict[str, Any] = r.json()["error"]
    return err


def _live(http: httpx.Client, doc: dict[str, Any]) -> tuple[str, dict[str, str]]:
    r = http.post("/api/runs", json=doc)
    assert r.status_code == 201, r.text
    rid = str(r.json()["id"])
    wait_for(lambda: http.get(f"/api/runs/{rid}/live").status_code == 200, what="session running")
    token = http.post(f"/api/runs/{rid}/lease").json()["token"]
    return rid, {"X-Lease-Token": token}


def _bench(http: httpx.Client) -> str:
    r = http.post("/api/runs", json={"kind": "bench", "duration_s": 0.2})
    assert r.status_code == 201, r.text
    rid = str(r.json()["id"])
    wait_terminal(http, rid)
    return rid


def test_stop_estop_release_pause_resume_repeat_with_2xx_and_the_same_state(http: httpx.Client) -> None:
    rid, hdr = _live(http, {**LIVE, "sequence": [HOLD, HOLD]})
    live = f"/api/runs/{rid}"
    for action, state in (("pause", "paused"), ("pause", "paused"), ("resume", "running"), ("resume", "running")):
        r = http.post(f"{live}/{action}", headers=hdr)
        assert r.status_code == 200 and r.json()["state"] == state, (action, r.text)
    assert http.delete(f"{live}/lease", headers=hdr).status_code == 204
    assert http.delete(f"{live}/lease", headers=hdr).status_code == 204  # released already: the same 204
    assert _error(http.delete(f"{live}/lease", headers={"X-Lease-Token": "not-one"}), 409)["field"] == "X-Lease-Token"
    hdr = {"X-Lease-Token": http.post(f"{live}/lease").json()["token"]}
    for _ in range(2):
        r = http.post(f"{live}/estop", headers=hdr)
        assert r.status_code == 202 and r.json() == {"id": rid, "status": "e_stopped"}, r.text
    assert http.get(f"{live}/live").json()["state"] == "safe"
    r = http.post(f"{live}/stop", headers=hdr)
    assert r.status_code == 202 and r.json()["status"] == "stopping", r.text
    final = wait_terminal(http, rid)["status"]
    assert final == "e_stopped"  # a stop from the safe state keeps the e-stop as the cause
    for path in ("stop", "estop"):
        r = http.post(f"{live}/{path}", headers=hdr)
        assert r.status_code == 202 and r.json() == {"id": rid, "status": final}, (path, r.text)
    assert http.delete(f"{live}/lease", headers=hdr).status_code == 204  # the lease ended with the session


def test_release_and_cancel_repeat_with_2xx_renewal_needs_no_takeover_and_resume_needs_a_sequence(http: httpx.Client) -> None:
    rid, hdr = _live(http, LIVE)
    live = f"/api/runs/{rid}"
    for _ in range(2):  # the holder renews with its own token: no takeover, the same token
        r = http.post(f"{live}/lease", headers=hdr)
        assert r.status_code == 200 and r.json()["token"] == hdr["X-Lease-Token"], r.text
    # a held lease is taken without its token only with takeover, whoever asks (the token says who holds it)
    err = _error(http.post(f"{live}/lease"), 409)
    assert err["field"] == "X-Lease-Token" and "takeover=true" in err["message"]
    assert _error(http.delete(f"{live}/lease"), 409)["field"] == "X-Lease-Token"  # held: a release needs its token
    for action in ("pause", "resume"):  # both refuse a session without a sequence, naming why
        err = _error(http.post(f"{live}/{action}", headers=hdr), 409)
        assert err["field"] == "sequence" and "runs no sequence" in err["message"], (action, err)
    assert http.delete(f"{live}/lease", headers=hdr).status_code == 204
    assert http.delete(f"{live}/lease").status_code == 204  # no lease held: without a token the same 204
    r = http.post(f"{live}/cancel")
    assert r.status_code == 202 and r.json() == {"id": rid, "status": "cancelling"}, r.text
    assert wait_terminal(http, rid)["status"] == "cancelled"
    for _ in range(2):  # cancelled already: the same answer, as a repeated stop or e-stop gives its final status
        r = http.post(f"{live}/cancel")
        assert r.status_code == 202 and r.json() == {"id": rid, "status": "cancelled"}, r.text
    assert http.delete(f"{live}/lease").status_code == 204  # the lease ended with the session
    paths = http.get("/openapi.json").json()["paths"]
    for path, method, words in (
        ("/api/runs/{run_id}/resume", "post", "409 naming ``sequence``"),
        ("/api/runs/{run_id}/cancel", "post", "idempotent"),
        ("/api/runs/{run_id}/lease", "delete", "idempotent"),
    ):
        assert words in paths[path][method]["description"], (path, paths[path][method].get("description"))


def test_pause_of_a_session_without_a_sequence_is_a_409_naming_why(http: httpx.Client) -> None:
    rid, hdr = _live(http, LIVE)
    err = _error(http.post(f"/api/runs/{rid}/pause", headers=hdr), 409)
    assert err["field"] == "sequence" and "runs no sequence" in err["message"]
    assert http.get(f"/api/runs/{rid}/live").json()["state"] == "running"
    assert http.post(f"/api/runs/{rid}/stop", headers=hdr).status_code == 202


def test_sweep_members_are_the_sweeps_creators_and_name_their_sweep(http: httpx.Client) -> None:
    doc = {
        "kind": "sweep",
        "base": {"kind": "bench", "duration_s": 0.5, "throttle": {"type": "constant", "value_deg": 5.0}},
        "grid": {"throttle.value_deg": [3.0, 6.0]},
        "keep_signals": True,
    }
    sweep = wait_terminal(http, http.post("/api/runs", json=doc).json()["id"])
    assert sweep["status"] == "succeeded" and sweep["created_by"] == "local"
    members = http.get(f"/api/runs/{sweep['id']}/members").json()["items"]
    assert len(members) == 2
    for m in members:
        own = http.get(f"/api/runs/{m['run_id']}").json()
        assert (own["created_by"], own["sweep_id"], own["rerun_of"]) == ("local", sweep["id"], None)
    listed = {r["id"]: r for r in http.get("/api/runs", params={"limit": 10}).json()["items"]}
    assert listed[members[0]["run_id"]]["sweep_id"] == sweep["id"]


def test_rerun_refuses_a_body_and_both_creations_answer_location(http: httpx.Client) -> None:
    rid = _bench(http)
    err = _error(http.post(f"/api/runs/{rid}/rerun", json={"duration_s": 5}), 422)
    assert err["field"] == "<body>" and "takes no body" in err["message"]
    r = http.post(f"/api/runs/{rid}/rerun")
    assert r.status_code == 201 and r.headers["Location"] == r.json()["url"] == f"/api/runs/{r.json()['id']}"
    assert http.post(f"/api/runs/{rid}/rerun", json={}).status_code == 201  # an empty object is no body
    r = http.post("/api/datasets/from-run", json={"run_id": rid})
    assert r.status_code == 201, r.text
    assert r.headers["Location"] == r.json()["url"] and http.get(r.headers["Location"]).status_code == 200
    csv = b"time_s,u,y\n0,1,2\n0.01,1,2\n0.02,1,3\n0.03,1,3\n"
    r = http.post("/api/datasets", files={"file": ("tiny.csv", csv, "text/csv")})
    assert r.status_code == 201, r.text
    assert r.headers["Location"] == r.json()["url"] == f"/api/datasets/{r.json()['id']}"
    assert http.get(r.headers["Location"]).status_code == 200
    # the mapping's time column names the file's time column (as time_column does)
    csv = b"x [s],u,y\n0,1,2\n0.01,1,2\n0.02,1,3\n0.03,1,3\n"
    mapping = json.dumps({"time": "x", "input": "u", "output": "y"})
    r = http.post("/api/datasets", files={"file": ("mapped.csv", csv, "text/csv")}, data={"mapping": mapping})
    assert r.status_code == 201, r.text
    assert r.json()["n_samples"] == 4, r.json()


def test_an_unknown_query_parameter_is_a_422_naming_it_and_the_allowed_ones(http: httpx.Client) -> None:
    rid = _bench(http)
    err = _error(http.get(f"/api/runs/{rid}/signals", params={"start_s": 1}), 422)
    assert err["field"] == "start_s" and "t0" in err["message"] and "max_points" in err["message"]
    assert _error(http.get("/api/runs", params={"kindd": "bench"}), 422)["field"] == "kindd"
    assert _error(http.get("/api/models", params={"page": 2}), 422)["field"] == "page"
    assert _error(http.get("/api/health", params={"x": 1}), 422)["message"].endswith("takes: none")
    assert http.get(f"/api/runs/{rid}/signals", params={"t0": 0, "max_points": 10}).status_code == 200


def test_the_stream_refuses_an_unknown_query_parameter_as_it_refuses_an_unknown_channel(
    http: httpx.Client, server: tuple[str, Path]
) -> None:
    rid = _bench(http)
    base = server[0].replace("http://", "ws://") + f"/api/runs/{rid}/stream"
    closes = {}
    for query, field in (("channel=speed_rpm", "channel"), ("channels=speed", "channels"), ("channels=,", "channels,")):
        with connect(f"{base}?{query}", open_timeout=10) as ws:
            msg = json.loads(ws.recv(timeout=10))
            assert msg["type"] == "error" and msg["error"]["status"] == 422 and msg["error"]["code"] == "invalid", msg
            assert msg["error"]["field"] == field.rstrip(","), msg
            with pytest.raises(ConnectionClosed):
                ws.recv(timeout=10)
            closes[field] = (ws.close_code, ws.close_reason, msg["error"]["message"])
    code, reason, message = closes["channel"]
    assert (
        code == closes["channels"][0] == 4422
        and reason == message == "unknown query parameter 'channel'; this endpoint takes: channels"
    )
    # an unknown channel's error lists the channels there are, as the signals endpoints do
    assert closes["channels"][2].startswith("unknown channel(s) speed; the stream has: speed_rpm, "), closes["channels"]
    # a list that names no channel is refused too (it sent every channel's frames, as if none were asked)
    assert closes["channels,"][0] == 4422 and closes["channels,"][2].startswith("channels ',' names no channel")
    err = _error(http.get(f"/api/runs/{rid}/signals", params={"channels": " , "}), 422)
    assert err["field"] == "channels" and "names no channel" in err["message"], err
    with connect(f"{base}?channels=speed_rpm", open_timeout=10) as ws:  # the declared one is still taken
        assert json.loads(ws.recv(timeout=10))["type"] == "hello"


def test_run_kind_and_status_are_enums_in_the_openapi_schema(http: httpx.Client) -> None:
    schemas = http.get("/openapi.json").json()["components"]["schemas"]
    for name in ("RunPublic", "RunSummary", "RunCreated"):
        props = schemas[name]["properties"]
        assert props["kind"]["enum"] == list(RUN_KINDS), name
        assert props["status"]["enum"] == list(get_args(RunStatusName)), name


def test_an_action_on_the_wrong_run_kind_is_always_a_409_wrong_kind(http: httpx.Client) -> None:
    rid = _bench(http)
    calls = [
        ("GET", f"/api/runs/{rid}/members"),
        ("GET", f"/api/runs/{rid}/live"),
        ("POST", f"/api/runs/{rid}/lease"),
        ("POST", f"/api/runs/{rid}/stop"),
        ("POST", f"/api/runs/{rid}/estop"),
        ("POST", f"/api/runs/{rid}/pause"),
        ("DELETE", f"/api/runs/{rid}/lease"),
        ("GET", f"/api/runs/{rid}/points.csv"),
    ]
    for method, path in calls:
        err = _error(http.request(method, path), 409)
        assert err["code"] == "wrong_kind" and err["field"] == "kind" and "is a bench run" in err["message"], path


def test_live_commands_take_numbers_only(http: httpx.Client) -> None:
    rid, hdr = _live(http, LIVE)
    err = _error(http.post(f"/api/runs/{rid}/commands", json={"throttle_deg": "8"}, headers=hdr), 422)
    assert err["field"] == "throttle_deg"
    r = http.post(f"/api/runs/{rid}/commands", json={"throttle_deg": 8}, headers=hdr)  # an integer is a number
    assert r.status_code == 200 and r.json()["throttle_deg"] == 8.0, r.text
    # the live ramp and limit edits and the tuner are as strict
    err = _error(http.put(f"/api/runs/{rid}/ramps", json={"speed_rpm_per_s": "500"}, headers=hdr), 422)
    assert "speed_rpm_per_s" in err["field"]
    limit = {"name": "overspeed", "warning": "5000", "trip": 5800}
    err = _error(http.put(f"/api/runs/{rid}/limits", json=limit, headers=hdr), 422)
    assert "warning" in err["field"]
    assert http.put(f"/api/runs/{rid}/ramps", json={"speed_rpm_per_s": 500}, headers=hdr).status_code == 200
    err = _error(http.post("/api/tuner", json={"model_id": "x", "derivative": "no"}), 422)
    assert "derivative" in err["field"]
    # the session's log names the person who acted (auth off: local), not a fixed word
    assert http.post(f"/api/runs/{rid}/stop", headers=hdr).status_code == 202
    run = http.get(f"/api/runs/{rid}").json()
    while run["status"] in ("queued", "running"):
        time.sleep(0.2)
        run = http.get(f"/api/runs/{rid}").json()
    assert run["reason"].startswith("stopped by local"), run["reason"]
    assert [e["message"] for e in run["events"] if e["kind"] == "ramps"] and all(
        "local" in e["message"] for e in run["events"] if e["kind"] == "ramps"
    ), run["events"]


def test_a_step_after_the_runs_end_is_a_422_naming_the_step_and_the_duration(http: httpx.Client) -> None:
    doc = {"kind": "bench", "duration_s": 5, "throttle": {"type": "steps", "initial_deg": 5, "steps": [[1, 10], [6, 3]]}}
    err = _error(http.post("/api/runs", json=doc), 422)
    assert err["field"] == "throttle.steps.1" and "6 s" in err["message"] and "duration_s = 5 s" in err["message"]
    load = {"mode": "torque", "load": {"type": "steps", "initial_nm": 40, "steps": [[9, 50]]}}
    err = _error(http.post("/api/runs", json={"kind": "bench", "duration_s": 5, "dyno": load}), 422)
    assert err["field"] == "dyno.load.steps.0"
    assert http.post("/api/runs", json={**doc, "duration_s": 6}).status_code == 201  # a step at the end is within


def test_models_page_by_keyset_cursor_as_the_run_list_does(http: httpx.Client, server: tuple[str, Path]) -> None:
    # seven stored models, two of them sharing a timestamp (the cursor's id tie-break)
    engine = create_engine(Settings(data_dir=server[1]).resolved_database_url)
    t0 = utcnow()
    times = [t0 - timedelta(seconds=s) for s in (0, 1, 1, 2, 3, 4, 5)]
    with Session(engine) as s:
        for k, t in enumerate(times):
            s.add(ModelRow(id=f"cursor-{k}", run_id="cursor-run", name=f"m{k}", data={"method": "ss"}, created_at=t))
        s.commit()
    engine.dispose()
    seen: list[str] = []
    cursor = None
    while True:
        page = http.get(
            "/api/models", params={"run_id": "cursor-run", "limit": 3, **({"cursor": cursor} if cursor else {})}
        ).json()
        seen += [m["id"] for m in page["items"]]
        assert page["has_more"] == (page["next_cursor"] is not None)
        if not page["has_more"]:
            break
        cursor = page["next_cursor"]
    offset = [m["id"] for m in http.get("/api/models", params={"run_id": "cursor-run", "limit": 50}).json()["items"]]
    assert seen == offset and len(seen) == 7 and offset[1:3] == ["cursor-2", "cursor-1"]
    err = _error(http.get("/api/models", params={"cursor": cursor or "x", "offset": 3}), 422)
    assert err["field"] == "cursor"


def test_every_stream_message_type_and_event_kind_is_documented(http: httpx.Client, server: tuple[str, Path]) -> None:
    description = http.get("/openapi.json").json()["info"]["description"]
    for t in STREAM_MESSAGES:
        assert f'"type": "{t}"' in description, t
    for kind in STREAM_EVENT_KINDS:
        assert f"`{kind}`" in description, kind
    # what a real stream sends: a live session with a command, an e-stop and a stop
    rid, hdr = _live(http, LIVE)
    url = server[0].replace("http://", "ws://") + f"/api/runs/{rid}/stream?channels=speed_rpm"
    msgs: list[dict[str, Any]] = []
    with connect(url, open_timeout=10) as ws:
        msgs.append(json.loads(ws.recv(timeout=10)))
        http.post(f"/api/runs/{rid}/commands", json={"throttle_deg": 9}, headers=hdr)
        http.post(f"/api/runs/{rid}/estop", headers=hdr)
        http.post(f"/api/runs/{rid}/stop", headers=hdr)
        deadline = time.monotonic() + 30
        while msgs[-1]["type"] != "end" and time.monotonic() < deadline:
            msgs.append(json.loads(ws.recv(timeout=30)))
    with connect(server[0].replace("http://", "ws://") + "/api/runs/nope/stream", open_timeout=10) as ws:
        msgs.append(json.loads(ws.recv(timeout=10)))
    types = {m["type"] for m in msgs}
    assert types == set(STREAM_MESSAGES), types  # hello, frame, event, end, error: each sent, none undocumented
    kinds = {m["kind"] for m in msgs if m["type"] == "event"}
    assert {"command", "emergency_stop", "state"} <= kinds <= set(STREAM_EVENT_KINDS), kinds


def test_every_event_kind_the_code_emits_is_in_the_catalogue() -> None:
    # the oracle: each event dict literal ("time_s" ... "kind": "...") in engine_core and server, and the flag table
    sources = [*(REPO / "engine_core").rglob("*.py"), *(REPO / "server").rglob("*.py")]
    found: set[str] = set()
    for path in sources:
        text = path.read_text()
        # "kind": "a" if <condition> else "b" emits a or b (not the condition's strings)
        for m in re.finditer(r'"time_s":[^{}]{0,80}?"kind":\s*"([a-z_]+)"(?:\s+if [^{}]+? else\s+"([a-z_]+)")?', text):
            found |= {k for k in m.groups() if k}
        for m in re.finditer(r'"kind":\s*"([a-z_]+)",\s*\n?\s*"(?:by|message)"', text):
            found.add(m.group(1))
        found |= set(re.findall(r'\(L\.FLAG_[A-Z_]+, "([a-z_]+)"', text))
    assert {"trip", "command", "alarm", "lease_takeover", "sequence", "overspeed_warning"} <= found, found
    assert found <= set(STREAM_EVENT_KINDS), found - set(STREAM_EVENT_KINDS)


def test_a_run_that_streams_no_signals_says_so_in_its_hello_and_refuses_channels(
    http: httpx.Client, server: tuple[str, Path]
) -> None:
    """Found in review: an identification (or cruise, validation) run's hello listed the 25 bench channels it never
    sends, and ``?channels=`` of them was taken.  Only bench runs and live sessions stream signals."""
    rid = http.post("/api/runs", json={"kind": "identification", "methods": ["ss"]}).json()["id"]
    assert wait_terminal(http, rid, timeout_s=120.0)["status"] == "succeeded"
    base = server[0].replace("http://", "ws://") + f"/api/runs/{rid}/stream"
    with connect(base, open_timeout=10) as ws:
        hello = json.loads(ws.recv(timeout=10))
        assert hello["type"] == "hello" and hello["units"] == {}, hello
        assert json.loads(ws.recv(timeout=10))["type"] == "end"
    with connect(f"{base}?channels=speed_rpm", open_timeout=10) as ws:
        msg = json.loads(ws.recv(timeout=10))
        assert msg["type"] == "error" and msg["error"]["field"] == "channels", msg
        assert "streams its progress, not signals" in msg["error"]["message"]
        with pytest.raises(ConnectionClosed):
            ws.recv(timeout=10)
        assert ws.close_code == 4422
