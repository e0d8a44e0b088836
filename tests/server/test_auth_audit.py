"""The audit trail and what it records: one entry per successful state change, none on failure;
runs attributed to their owner; the live lease held by a person with a visible takeover; soft delete,
restore and purge; filters, CSV export; the table is append-only."""

from __future__ import annotations

import csv
import io
import sqlite3
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from tests.server.auth_helpers import Caller, add_users, login
from tests.server.conftest import TERMINAL, wait_for
from tests.server.test_auth_matrix import UNSAFE, endpoints

USERS = {
    "admin1": "admin",
    "engineer1": "engineer",
    "engineer2": "engineer",
    "operator1": "operator",
    "operator2": "operator",
    "viewer1": "viewer",
}
SHORT = {"kind": "bench", "duration_s": 0.2}
LIVE = {"kind": "live", "realtime_factor": 1.0, "max_duration_s": 600.0}


class World:
    def __init__(self, client: TestClient) -> None:
        self.client = client
        self.who = {name: login(client, name, role) for name, role in USERS.items()}

    def call(self, name: str, method: str, path: str, **kw: Any) -> Any:
        return self.who[name].request(self.client, method, path, **kw)

    def audit_total(self) -> int:
        """Entries of state changes (refusals, ``refused.*``, are logged apart)."""
        return int(self.call("admin1", "GET", "/api/audit", params={"limit": 1}).json()["total"]) - self.refused_total()

    def refused_total(self) -> int:
        return int(self.call("admin1", "GET", "/api/audit", params={"limit": 1, "action": "refused."}).json()["total"])

    def last_entry(self, action: str | None = None) -> dict[str, Any]:
        params: dict[str, Any] = {"limit": 1, **({"action": action} if action else {})}
        items: list[dict[str, Any]] = self.call("admin1", "GET", "/api/audit", params=params).json()["items"]
        return items[0]

    def finished_run(self, owner: str = "engineer1") -> str:
        rid: str = self.call(owner, "POST", "/api/runs", json=SHORT).json()["id"]
        status = wait_for(
            lambda: (s := self.call("viewer1", "GET", f"/api/runs/{rid}").json()["status"]) in TERMINAL and s,
            timeout_s=60,
            what=f"run {rid}",
        )
        assert status == "succeeded"
        return rid

    def live_run(self, owner: str = "operator1", **doc: Any) -> str:
        r = self.call(owner, "POST", "/api/runs", json={**LIVE, **doc})
        assert r.status_code == 201, r.text
        return str(r.json()["id"])

    def lease(self, rid: str, name: str = "operator1") -> dict[str, str]:
        r = self.call(name, "POST", f"/api/runs/{rid}/lease")
        assert r.status_code == 200, r.text
        return {"X-Lease-Token": r.json()["token"]}


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Iterator[World]:
    settings = Settings(
        data_dir=tmp_path_factory.mktemp("audit"),
        auth="on",
        max_workers=1,
        warm_up=False,
        live_unattended_stop_s=0.0,
        max_live_sessions=32,
        quota_live_sessions=32,
    )
    app = create_app(settings)
    add_users(app, USERS)
    with TestClient(app) as client:
        yield World(client)


Scenario = Callable[[World], tuple[Callable[[], Any], Callable[[], Any], str]]
"""Sets up, then returns (succeeding call, a call that then fails, target the entry must name; NEW = the id created)."""
NEW = "<the created id>"


def _run_create(w: World) -> Any:
    return (
        lambda: w.call("engineer1", "POST", "/api/runs", json=SHORT),
        lambda: w.call("engineer1", "POST", "/api/runs", json={"kind": "bench", "duration_s": -1}),
        NEW,
    )


def _annotate(w: World) -> Any:
    rid = w.finished_run()
    return (
        lambda: w.call("engineer1", "PATCH", f"/api/runs/{rid}", json={"label": "checked"}),
        lambda: w.call("engineer2", "PATCH", f"/api/runs/{rid}", json={"label": "not mine"}),
        rid,
    )


def _delete(w: World) -> Any:
    rid = w.finished_run()
    return (
        lambda: w.call("engineer1", "DELETE", f"/api/runs/{rid}"),
        lambda: w.call("engineer2", "DELETE", f"/api/runs/{rid}"),
        rid,
    )


def _cancel(w: World) -> Any:
    rid, done = w.live_run(), w.finished_run()
    return (
        lambda: w.call("operator1", "POST", f"/api/runs/{rid}/cancel"),
        lambda: w.call("engineer1", "POST", f"/api/runs/{done}/cancel"),
        rid,
    )


def _rerun(w: World) -> Any:
    rid = w.finished_run()
    return (
        lambda: w.call("engineer1", "POST", f"/api/runs/{rid}/rerun"),
        lambda: w.call("engineer1", "POST", "/api/runs/nope/rerun"),
        rid,
    )


def _live(action: str) -> Scenario:
    def scenario(w: World) -> Any:
        rid = w.live_run()
        hdr = w.lease(rid) if action != "lease" else {}
        ok: dict[str, Callable[[], Any]] = {
            "lease": lambda: w.call("operator1", "POST", f"/api/runs/{rid}/lease"),
            "release": lambda: w.call("operator1", "DELETE", f"/api/runs/{rid}/lease", headers=hdr),
            "commands": lambda: w.call("operator1", "POST", f"/api/runs/{rid}/commands", json={"throttle_deg": 8.0}, headers=hdr),
            "stop": lambda: w.call("operator1", "POST", f"/api/runs/{rid}/stop", headers=hdr),
            "estop": lambda: w.call("operator2", "POST", f"/api/runs/{rid}/estop"),  # another operator, no lease
        }
        bad: dict[str, Callable[[], Any]] = {
            "lease": lambda: w.call("operator1", "POST", "/api/runs/nope/lease"),
            "release": lambda: w.call("operator1", "DELETE", f"/api/runs/{rid}/lease", headers={"X-Lease-Token": "x"}),
            "commands": lambda: w.call(
                "operator1", "POST", f"/api/runs/{rid}/commands", json={"throttle_deg": 95.0}, headers=hdr
            ),
            # (a stop repeated after the session ended is idempotent, whatever the token: it answers the final status)
            "stop": lambda: w.call("operator2", "POST", "/api/runs/nope/stop", headers={"X-Lease-Token": "x"}),
            "estop": lambda: w.call("engineer1", "POST", f"/api/runs/{rid}/estop"),
        }
        return ok[action], bad[action], rid

    return scenario


def _logout(w: World) -> Any:
    fresh = login(w.client, "viewer1", "viewer")
    bad = Caller(fresh.username, fresh.role, "cookie", {"X-CSRF-Token": "wrong"}, fresh.cookies)
    return (
        lambda: fresh.request(w.client, "POST", "/api/auth/logout"),
        lambda: bad.request(w.client, "POST", "/api/auth/logout"),
        "",
    )


def _token_create(w: World) -> Any:
    return (
        lambda: w.call("engineer1", "POST", "/api/tokens", json={"name": "ci"}),
        lambda: w.call("engineer1", "POST", "/api/tokens", json={"role": "admin"}),
        NEW,
    )


def _token_revoke(w: World) -> Any:
    token_id = w.call("engineer1", "POST", "/api/tokens", json={"name": "x"}).json()["id"]
    return (
        lambda: w.call("engineer1", "DELETE", f"/api/tokens/{token_id}"),
        lambda: w.call("engineer2", "DELETE", f"/api/tokens/{token_id}"),
        token_id,
    )


def _user_create(w: World) -> Any:
    body = {"username": "newbie", "password": "a-long-password", "role": "viewer"}
    return (
        lambda: w.call("admin1", "POST", "/api/users", json=body),
        lambda: w.call("admin1", "POST", "/api/users", json=body),
        "newbie",
    )


def _user_role(w: World) -> Any:
    w.call("admin1", "POST", "/api/users", json={"username": "promote", "password": "a-long-password", "role": "viewer"})
    return (
        lambda: w.call("admin1", "PATCH", "/api/users/promote", json={"role": "engineer"}),
        lambda: w.call("admin1", "PATCH", "/api/users/nobody", json={"role": "engineer"}),
        "promote",
    )


def _password(w: World) -> Any:
    w.call("admin1", "POST", "/api/users", json={"username": "rotator", "password": "a-long-password", "role": "viewer"})
    me = login(w.client, "rotator", "viewer", password="a-long-password")
    body = {"current_password": "a-long-password", "new_password": "another-long-one"}
    return (
        lambda: me.request(w.client, "POST", "/api/auth/password", json=body),
        lambda: me.request(w.client, "POST", "/api/auth/password", json=body),  # no longer the current one
        "",
    )


def _password_reset(w: World) -> Any:
    w.call("admin1", "POST", "/api/users", json={"username": "locked-out", "password": "a-long-password", "role": "viewer"})
    return (
        lambda: w.call("admin1", "PUT", "/api/users/locked-out/password", json={"new_password": "set-by-admin-1"}),
        lambda: w.call("admin1", "PUT", "/api/users/locked-out/password", json={"new_password": "short"}),
        "locked-out",
    )


def _user_remove(w: World) -> Any:
    w.call("admin1", "POST", "/api/users", json={"username": "leaver", "password": "a-long-password", "role": "viewer"})
    return (
        lambda: w.call("admin1", "DELETE", "/api/users/leaver"),
        lambda: w.call("admin1", "DELETE", "/api/users/admin1"),
        "leaver",
    )  # the last admin stays


def _restore(w: World) -> Any:
    rid = w.finished_run()
    assert w.call("engineer1", "DELETE", f"/api/runs/{rid}").status_code == 204
    return (
        lambda: w.call("admin1", "POST", f"/api/runs/{rid}/restore"),
        lambda: w.call("admin1", "POST", "/api/runs/nope/restore"),
        rid,
    )


def _retention(w: World) -> Any:
    return (
        lambda: w.call("admin1", "PUT", "/api/admin/retention", json={"retention_days": 10}),
        lambda: w.call("admin1", "PUT", "/api/admin/retention", json={"retention_days": -1}),
        "",
    )


def _live_action(action: str) -> Scenario:
    """Scenarios of the session's own actions: the lease holder succeeds, a request the session refuses fails."""

    def scenario(w: World) -> Any:
        if action in ("skip", "pause", "resume"):  # skip and pause need a live sequence
            step = {"label": "hold", "dyno_mode": "speed", "setpoint_rpm": 2000, "throttle_deg": 5, "dwell_s": 600}
            r = w.call("operator1", "POST", "/api/runs", json={**LIVE, "sequence": [step, step]})
            assert r.status_code == 201, r.text
            rid = str(r.json()["id"])
        else:  # a short coast-down tail: a reset waits for it
            rid = w.live_run(safe_state={"tail_s": 0.2}) if action == "reset" else w.live_run()
        hdr = w.lease(rid)
        live = f"/api/runs/{rid}"
        if action == "resume":
            assert w.call("operator1", "POST", f"{live}/pause", headers=hdr).status_code == 200
        if action == "reset":
            assert w.call("operator1", "POST", f"{live}/estop", headers=hdr).status_code == 202
            # a reset is accepted once the coast-down tail is recorded
            wait_for(
                lambda: w.call("viewer1", "GET", f"{live}/live").json()["tail_done"], timeout_s=60, what="the coast-down tail"
            )
        limit = {"name": "overspeed", "warning": 5000.0, "trip": 5500.0}
        ok: dict[str, Callable[[], Any]] = {
            "reset": lambda: w.call("operator1", "POST", f"{live}/reset", json={"acknowledge": True}, headers=hdr),
            "acknowledge": lambda: w.call("operator1", "POST", f"{live}/acknowledge", headers=hdr),
            "pause": lambda: w.call("operator1", "POST", f"{live}/pause", headers=hdr),
            "resume": lambda: w.call("operator1", "POST", f"{live}/resume", headers=hdr),
            "limits": lambda: w.call("operator1", "PUT", f"{live}/limits", json=limit, headers=hdr),
            "ramps": lambda: w.call("operator1", "PUT", f"{live}/ramps", json={"speed_rpm_per_s": 500.0}, headers=hdr),
            "skip": lambda: w.call("operator1", "POST", f"{live}/skip", headers=hdr),
        }
        bad: dict[str, Callable[[], Any]] = {
            "reset": lambda: w.call("operator1", "POST", f"{live}/reset", json={"acknowledge": False}, headers=hdr),
            "acknowledge": lambda: w.call("operator1", "POST", f"{live}/acknowledge", headers={"X-Lease-Token": "x"}),
            "pause": lambda: w.call("operator1", "POST", "/api/runs/nope/pause", headers=hdr),
            "resume": lambda: w.call("operator1", "POST", f"{live}/resume", headers={"X-Lease-Token": "x"}),
            "limits": lambda: w.call("operator1", "PUT", f"{live}/limits", json={**limit, "trip": 9999.0}, headers=hdr),
            "ramps": lambda: w.call("operator1", "PUT", f"{live}/ramps", json={"speed_rpm_per_s": -1.0}, headers=hdr),
            "skip": lambda: w.call("operator1", "POST", f"{live}/skip", headers={"X-Lease-Token": "x"}),
        }
        return ok[action], bad[action], rid

    return scenario


_CSV = b"time_s [s],throttle_deg [deg],engine_torque_nm [Nm]\n" + b"".join(
    f"{k * 0.01:.2f},{5 + (k % 7) * 0.1:.1f},{60 + (k % 5):.1f}\n".encode() for k in range(300)
)


def _dataset(w: World, name: str = "audit") -> str:
    r = w.call("engineer1", "POST", "/api/datasets", files={"file": ("log.csv", _CSV, "text/csv")}, data={"name": name})
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


def _dataset_create(w: World) -> Any:
    return (
        lambda: w.call("engineer1", "POST", "/api/datasets", files={"file": ("log.csv", _CSV, "text/csv")}),
        lambda: w.call("engineer1", "POST", "/api/datasets", files={"file": ("log.csv", b"not,a\ntable", "text/csv")}),
        NEW,
    )


def _dataset_from_run(w: World) -> Any:
    rid = w.finished_run()
    return (
        lambda: w.call("engineer1", "POST", "/api/datasets/from-run", json={"run_id": rid}),
        lambda: w.call("engineer1", "POST", "/api/datasets/from-run", json={"run_id": "nope"}),
        NEW,
    )


def _dataset_update(w: World) -> Any:
    did = _dataset(w)
    return (
        lambda: w.call("engineer1", "PATCH", f"/api/datasets/{did}", json={"name": "renamed"}),
        lambda: w.call("engineer1", "PATCH", "/api/datasets/nope", json={"name": "x"}),
        did,
    )


def _dataset_delete(w: World) -> Any:
    did = _dataset(w)
    return (
        lambda: w.call("engineer1", "DELETE", f"/api/datasets/{did}"),
        lambda: w.call("engineer1", "DELETE", f"/api/datasets/{did}"),  # already gone
        did,
    )


def _dataset_restore(w: World) -> Any:
    did = _dataset(w)
    assert w.call("engineer1", "DELETE", f"/api/datasets/{did}").status_code == 204
    return (
        lambda: w.call("admin1", "POST", f"/api/datasets/{did}/restore"),
        lambda: w.call("admin1", "POST", f"/api/datasets/{did}/restore"),  # no longer deleted
        did,
    )


SCENARIOS: dict[tuple[str, str], tuple[str, Scenario]] = {
    ("POST", "/api/runs"): ("engineer1", _run_create),
    ("PATCH", "/api/runs/{run_id}"): ("engineer1", _annotate),
    ("DELETE", "/api/runs/{run_id}"): ("engineer1", _delete),
    ("POST", "/api/runs/{run_id}/cancel"): ("operator1", _cancel),
    ("POST", "/api/runs/{run_id}/rerun"): ("engineer1", _rerun),
    ("POST", "/api/runs/{run_id}/lease"): ("operator1", _live("lease")),
    ("DELETE", "/api/runs/{run_id}/lease"): ("operator1", _live("release")),
    ("POST", "/api/runs/{run_id}/commands"): ("operator1", _live("commands")),
    ("POST", "/api/runs/{run_id}/stop"): ("operator1", _live("stop")),
    ("POST", "/api/runs/{run_id}/estop"): ("operator2", _live("estop")),
    ("POST", "/api/auth/logout"): ("viewer1", _logout),
    ("POST", "/api/tokens"): ("engineer1", _token_create),
    ("DELETE", "/api/tokens/{token_id}"): ("engineer1", _token_revoke),
    ("POST", "/api/users"): ("admin1", _user_create),
    ("PATCH", "/api/users/{username}"): ("admin1", _user_role),
    ("DELETE", "/api/users/{username}"): ("admin1", _user_remove),
    ("POST", "/api/auth/password"): ("rotator", _password),
    ("PUT", "/api/users/{username}/password"): ("admin1", _password_reset),
    ("POST", "/api/runs/{run_id}/restore"): ("admin1", _restore),
    ("PUT", "/api/admin/retention"): ("admin1", _retention),
    **{
        ("POST", f"/api/runs/{{run_id}}/{a}"): ("operator1", _live_action(a))
        for a in ("reset", "acknowledge", "pause", "resume", "skip")
    },
    **{("PUT", f"/api/runs/{{run_id}}/{a}"): ("operator1", _live_action(a)) for a in ("limits", "ramps")},
    ("POST", "/api/datasets"): ("engineer1", _dataset_create),
    ("POST", "/api/datasets/from-run"): ("engineer1", _dataset_from_run),
    ("PATCH", "/api/datasets/{dataset_id}"): ("engineer1", _dataset_update),
    ("DELETE", "/api/datasets/{dataset_id}"): ("engineer1", _dataset_delete),
    ("POST", "/api/datasets/{dataset_id}/restore"): ("admin1", _dataset_restore),
}


def test_every_state_changing_endpoint_writes_one_entry_and_none_on_failure(world: World) -> None:
    audited = [
        (m, p, perm)
        for m, p, perm in endpoints(world.client.app)  # type: ignore[attr-defined]
        if m in UNSAFE and perm.role is not None and not perm.reads_only
    ]  # type: ignore[attr-defined]
    missing = [(m, p) for m, p, _ in audited if (m, p) not in SCENARIOS]
    assert not missing, f"add an audit scenario for {missing}"
    for method, path, perm in audited:
        actor, scenario = SCENARIOS[(method, path)]
        ok, bad, target = scenario(world)
        before = world.audit_total()
        r = ok()
        assert r.status_code < 300, (method, path, r.status_code, r.text)
        assert world.audit_total() == before + 1, f"{method} {path}: expected exactly one entry"
        entry = world.last_entry()
        assert entry["action"] == perm.audit and entry["actor"] == actor, (method, path, entry)  # type: ignore[attr-defined]
        assert entry["source"] == "testclient" and entry["at"]
        if target == NEW:
            assert entry["target"] == r.json()["id"], (method, path, entry)
        elif target:
            assert entry["target"] == target, (method, path, entry)
        if method == "POST" and path.endswith("/rerun"):
            assert entry["detail"]["created"] == r.json()["id"], entry
        refused = world.refused_total()
        r = bad()
        assert r.status_code >= 400, (method, path, r.status_code)
        assert world.audit_total() == before + 1, f"{method} {path}: a failed change ({r.status_code}) left an entry"
        # a 403 is recorded apart, as a refusal naming who tried what from where
        assert world.refused_total() == refused + (r.status_code == 403), (method, path, r.status_code)
        if r.status_code == 403:
            refusal = world.last_entry("refused.")
            assert refusal["action"] == f"refused.{perm.audit}", refusal  # type: ignore[attr-defined]
            assert refusal["source"] == "testclient" and refusal["actor"] != "-" and refusal["detail"]["reason"], refusal


def test_runs_record_their_owner_and_only_the_owner_or_an_admin_changes_them(world: World) -> None:
    rid = world.finished_run("engineer1")
    assert world.call("viewer1", "GET", f"/api/runs/{rid}").json()["created_by"] == "engineer1"
    assert any(
        r["id"] == rid and r["created_by"] == "engineer1"
        for r in world.call("viewer1", "GET", "/api/runs", params={"limit": 500}).json()["items"]
    )
    r = world.call("engineer2", "PATCH", f"/api/runs/{rid}", json={"label": "x"})
    assert r.status_code == 403 and "engineer1" in r.json()["error"]["message"]
    assert world.call("admin1", "PATCH", f"/api/runs/{rid}", json={"label": "by admin"}).status_code == 200
    # a live session needs the operator role
    r = world.call("engineer1", "POST", "/api/runs", json=LIVE)
    assert r.status_code == 403 and r.json()["error"]["field"] == "kind"


def test_lease_is_held_by_a_person_and_a_takeover_is_shown_to_the_holder(world: World) -> None:
    rid = world.live_run("operator1")
    hdr = world.lease(rid, "operator1")
    r = world.call("operator2", "POST", f"/api/runs/{rid}/lease")
    assert r.status_code == 409 and "operator1" in r.json()["error"]["message"]
    r = world.call("operator2", "POST", f"/api/runs/{rid}/lease", params={"takeover": "true"})
    assert r.status_code == 200 and r.json()["holder"] == "operator2"
    r = world.call("operator1", "POST", f"/api/runs/{rid}/commands", json={"throttle_deg": 9.0}, headers=hdr)
    assert r.status_code == 409 and "taken over by operator2" in r.json()["error"]["message"]
    r = world.call("operator1", "POST", f"/api/runs/{rid}/lease", headers=hdr)  # renewing says the same
    assert r.status_code == 409 and "taken over by operator2" in r.json()["error"]["message"]
    run = world.call("viewer1", "GET", f"/api/runs/{rid}").json()
    assert run["live"]["lease_holder"] == "operator2"
    assert any(
        e["kind"] == "lease_takeover" and "operator2 took over control from operator1" in e["message"] for e in run["events"]
    )
    assert world.call("operator2", "POST", f"/api/runs/{rid}/estop").status_code == 202


def test_entries_say_what_was_commanded_and_a_lease_heartbeat_is_not_a_change(world: World) -> None:
    """Found in review: every live.command and run.create entry had an empty detail, and the console's lease
    renewals (every 5 s) were 12 of 21 entries."""
    rid = world.live_run("operator1")
    created = world.last_entry("run.create")
    assert created["target"] == rid and created["detail"]["kind"] == "live", created
    hdr = world.lease(rid, "operator1")
    before = world.audit_total()
    for _ in range(3):  # the holder renewing with its token changes nothing
        assert world.call("operator1", "POST", f"/api/runs/{rid}/lease", headers=hdr).status_code == 200
    assert world.audit_total() == before
    r = world.call("operator1", "POST", f"/api/runs/{rid}/commands", json={"throttle_deg": 8.5}, headers=hdr)
    assert r.status_code == 200, r.text
    entry = world.last_entry("live.command")
    assert entry["target"] == rid and entry["detail"] == {"throttle_deg": 8.5}, entry
    r = world.call("operator1", "PUT", f"/api/runs/{rid}/ramps", json={"speed_rpm_per_s": 250.0}, headers=hdr)
    assert r.status_code == 200, r.text
    assert world.last_entry("live.ramps")["detail"]["speed_rpm_per_s"] == 250.0
    assert world.call("operator1", "POST", f"/api/runs/{rid}/stop", headers=hdr).status_code == 202
    wait_for(lambda: world.call("viewer1", "GET", f"/api/runs/{rid}").json()["status"] in TERMINAL, what="the stop")
    # found in the security review: a stop or e-stop of an ended session changed nothing but wrote an entry each
    before = world.audit_total()
    for action in ("stop", "estop"):
        assert world.call("operator2", "POST", f"/api/runs/{rid}/{action}").status_code == 202
    assert world.audit_total() == before
    done = world.finished_run()
    r = world.call("engineer1", "PATCH", f"/api/runs/{done}", json={"label": "new label", "notes": "n1"})
    assert r.status_code == 200, r.text
    assert world.last_entry("run.annotate")["detail"] == {"label": "new label", "notes": "n1"}


def test_soft_delete_restore_and_purge(world: World) -> None:
    rid = world.finished_run()
    assert world.call("engineer1", "DELETE", f"/api/runs/{rid}").status_code == 204
    assert world.call("viewer1", "GET", f"/api/runs/{rid}").status_code == 404
    assert rid not in [r["id"] for r in world.call("viewer1", "GET", "/api/runs", params={"limit": 500}).json()["items"]]
    deleted = world.call("admin1", "GET", "/api/admin/deleted-runs").json()
    assert next(d for d in deleted if d["id"] == rid)["deleted_by"] == "engineer1"
    assert world.call("admin1", "POST", f"/api/runs/{rid}/restore").status_code == 204
    assert world.call("viewer1", "GET", f"/api/runs/{rid}").status_code == 200
    # past the retention period the purge removes it for good, and says so in the audit log
    assert world.call("engineer1", "DELETE", f"/api/runs/{rid}").status_code == 204
    assert world.call("admin1", "PUT", "/api/admin/retention", json={"retention_days": 0}).status_code == 200
    retention = world.client.app.state.retention  # type: ignore[attr-defined]
    assert retention.purge() >= 1
    assert world.call("admin1", "POST", f"/api/runs/{rid}/restore").status_code == 404
    purged = world.call("admin1", "GET", "/api/audit", params={"action": "run.purge", "target": rid}).json()
    assert purged["total"] == 1 and purged["items"][0]["actor"] == "system"
    world.call("admin1", "PUT", "/api/admin/retention", json={"retention_days": 30})


def test_audit_filters_csv_and_append_only(world: World) -> None:
    world.finished_run("engineer2")
    page = world.call("admin1", "GET", "/api/audit", params={"actor": "engineer2", "action": "run."}).json()
    assert page["total"] >= 1 and all(e["actor"] == "engineer2" and e["action"].startswith("run.") for e in page["items"])
    logins = world.call("admin1", "GET", "/api/audit", params={"action": "auth.login"}).json()
    assert {e["actor"] for e in logins["items"]} >= {"admin1", "engineer1", "operator2"}
    r = world.call("admin1", "GET", "/api/audit.csv", params={"actor": "engineer2"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(r.text)))
    assert len(rows) == world.call("admin1", "GET", "/api/audit", params={"actor": "engineer2"}).json()["total"]
    assert all(row["actor"] == "engineer2" for row in rows)
    db_path = world.client.app.state.settings.data_dir / "enginebench.sqlite3"  # type: ignore[attr-defined]
    with sqlite3.connect(db_path) as conn:
        for sql in ("UPDATE audit_log SET actor = 'x'", "DELETE FROM audit_log"):
            with pytest.raises(sqlite3.IntegrityError, match="append-only"):
                conn.execute(sql)
