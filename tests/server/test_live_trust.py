"""Live operation you can trust (issue 10), over real HTTP to a uvicorn subprocess: the unload
interlock (409 naming ``confirm``), a reset refused until the coast-down tail is recorded (409
naming the seconds left), clamp episodes cleared in the alarm list, no underspeed trip in an
e-stop coast-down, skipped sequence steps in the run's summary."""

from __future__ import annotations

from typing import Any

import httpx

from tests.server.conftest import wait_for, wait_terminal


def start(http: httpx.Client, **doc: Any) -> tuple[str, dict[str, str]]:
    r = http.post("/api/runs", json={"kind": "live", "realtime_factor": 5.0, "max_duration_s": 120, **doc})
    assert r.status_code == 201, r.text
    rid = r.json()["id"]
    token = http.post(f"/api/runs/{rid}/lease").json()["token"]
    return rid, {"X-Lease-Token": token}


def live(http: httpx.Client, rid: str) -> dict[str, Any]:
    return http.get(f"/api/runs/{rid}/live").json()


def conflict(resp: httpx.Response, field: str, *words: str) -> str:
    assert resp.status_code == 409, resp.text
    err = resp.json()["error"]
    assert err["field"] == field, err
    for w in words:
        assert w in err["message"], err
    return str(err["message"])


def test_the_dyno_is_not_unloaded_under_load_without_confirm(live_server: str) -> None:
    with httpx.Client(base_url=live_server, timeout=30) as http:
        rid, hdr = start(http)
        assert http.post(f"/api/runs/{rid}/commands", json={"throttle_deg": 12.0}, headers=hdr).status_code == 200
        wait_for(lambda: live(http, rid)["readouts"].get("dyno_torque_nm", 0.0) > 40.0, what="the dyno under load")
        off = http.post(f"/api/runs/{rid}/commands", json={"dyno_mode": "off"}, headers=hdr)
        conflict(off, "confirm", "dyno off unloads the engine", "Nm absorbed", "above 10 Nm or 3000 rpm", "confirm = true")
        drop = http.post(f"/api/runs/{rid}/commands", json={"dyno_mode": "torque", "load_torque_nm": 0.0}, headers=hdr)
        conflict(drop, "confirm", "dyno torque control at 0 Nm drops the load")
        assert live(http, rid)["demand"]["dyno_mode"] == "speed"  # refused: nothing changed
        bad = http.post(f"/api/runs/{rid}/commands", json={"dyno_mode": "off", "confirm": "yes"}, headers=hdr)
        assert bad.status_code == 422 and bad.json()["error"]["field"] == "confirm", bad.text  # a JSON boolean only
        ok = http.post(f"/api/runs/{rid}/commands", json={"dyno_mode": "off", "throttle_deg": 5.0, "confirm": True}, headers=hdr)
        assert ok.status_code == 200 and ok.json()["dyno_mode"] == "off", ok.text
        http.post(f"/api/runs/{rid}/stop", headers=hdr)
        run = wait_terminal(http, rid)
        assert any(e["kind"] == "interlock_override" for e in run["events"])
        # the action log has the command, so a replay unloads the dyno where the operator did
        assert {"dyno_mode": "off", "throttle_deg": 5.0} in [a["args"] for a in run["summary"]["action_log"]]


def test_reset_is_refused_until_the_tail_is_recorded_and_the_underspeed_limit_keeps_quiet(live_server: str) -> None:
    with httpx.Client(base_url=live_server, timeout=30) as http:
        # default test limits: underspeed 600/400 rpm, 0.5 s, safe_state; a 10 s tail at 5x real time
        rid, hdr = start(http, safe_state={"tail_s": 10.0})
        wait_for(lambda: live(http, rid)["time_s"] > 1.0, what="1 s of running")
        assert abs(live(http, rid)["readouts"]["speed_rpm"] - 2000.0) < 10.0
        assert http.post(f"/api/runs/{rid}/estop", headers=hdr).status_code == 202
        early = http.post(f"/api/runs/{rid}/reset", json={"acknowledge": True}, headers=hdr)
        message = conflict(early, "tail_remaining_s", "coast-down tail is still being recorded", "of 10 s remain")
        remaining = float(message.split(": ")[1].split(" s of")[0])
        assert 7.0 < remaining <= 10.0, message
        st = live(http, rid)
        assert st["state"] == "safe" and 0.0 < st["tail_remaining_s"] <= 10.0
        st = wait_for(lambda: (s := live(http, rid))["tail_done"] and s, timeout_s=20, what="the 10 s tail")
        assert st["tail_remaining_s"] == 0.0
        assert st["readouts"]["speed_rpm"] < 5.0  # coasted to standstill
        assert [a for a in st["alarms"] if a["limit"] == "underspeed"] == []
        assert [t["to_state"] for t in st["transitions"]] == ["running", "e_stopped", "safe"]
        back = http.post(f"/api/runs/{rid}/reset", json={"acknowledge": True}, headers=hdr)
        assert back.status_code == 200 and back.json()["state"] == "running", back.text
        http.post(f"/api/runs/{rid}/stop", headers=hdr)
        wait_terminal(http, rid)


def test_clamp_episodes_clear_in_the_alarm_list_and_the_stored_run(live_server: str) -> None:
    with httpx.Client(base_url=live_server, timeout=30) as http:
        # 9 deg at 1000 rpm is more than the dyno absorbs: it holds the speed at its current clamp.  A command
        # cannot ask for that (the throttle's and the setpoint's ranges refuse it), a start document still can
        at_1000 = {"initial": {"speed_rpm": 1000.0, "throttle_deg": 9.0}, "dyno": {"setpoint_rpm": 1000.0}}
        rid, hdr = start(http, test_limits=[], **at_1000)
        refused = http.post(f"/api/runs/{rid}/commands", json={"throttle_deg": 9.5}, headers=hdr)
        assert refused.status_code == 422 and refused.json()["error"]["field"] == "throttle_deg", refused.text
        wait_for(lambda: {a["limit"] for a in live(http, rid)["alarms"]} >= {"current_clamp"}, what="the current clamp")
        clamp = next(a for a in live(http, rid)["alarms"] if a["limit"] == "current_clamp")
        assert clamp["level"] == "clamp" and clamp["cleared_time_s"] is None  # active while clamped
        assert http.post(f"/api/runs/{rid}/commands", json={"throttle_deg": 5.0}, headers=hdr).status_code == 200
        cleared = wait_for(
            lambda: [a for a in live(http, rid)["alarms"] if a["level"] == "clamp" and a["cleared_time_s"] is not None],
            what="the clamps cleared",
        )
        for a in cleared:
            assert a["cleared_time_s"] > a["time_s"]
        http.post(f"/api/runs/{rid}/stop", headers=hdr)
        run = wait_terminal(http, rid)
        stored = {a["limit"]: a for a in run["summary"]["alarms"] if a["level"] == "clamp"}
        assert stored["current_clamp"]["cleared_time_s"] is not None
        assert any(e["kind"] == "alarm_cleared" and e["limit"] == "current_clamp" for e in run["events"])


def test_skipped_steps_are_in_the_live_state_and_the_run_summary(live_server: str) -> None:
    steps = [
        {"label": "idle", "setpoint_rpm": 2000.0, "throttle_deg": 5.0, "dwell_s": 1.0, "record_s": 0.5},
        {"label": "long", "setpoint_rpm": 2400.0, "throttle_deg": 8.0, "dwell_s": 60.0, "record_s": 0.5},
        {"label": "last", "setpoint_rpm": 2200.0, "throttle_deg": 6.0, "dwell_s": 1.0, "record_s": 0.5},
    ]
    with httpx.Client(base_url=live_server, timeout=30) as http:
        rid, hdr = start(http, sequence=steps)
        wait_for(lambda: live(http, rid)["sequence"]["step"] == 2, what="step 2")
        st = http.post(f"/api/runs/{rid}/skip", headers=hdr).json()
        st = wait_for(lambda: (s := live(http, rid))["sequence"]["skipped"] and s, what="the skip")
        (skipped,) = st["sequence"]["skipped"]
        assert (skipped["step"], skipped["label"], skipped["by"]) == (2, "long", "local")
        run = wait_terminal(http, rid)
        assert run["status"] == "succeeded"
        (stored,) = run["summary"]["skipped_steps"]
        assert (stored["step"], stored["label"], stored["by"]) == (2, "long", "local")
        assert 1.0 <= stored["time_s"] < 10.0
        assert [p["step"] for p in run["summary"]["stationary_points"]] == [1, 3]
