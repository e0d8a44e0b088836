"""Browser test of the mode pairs: a session with engine control on stored models, switched live
n/α -> n/T -> T/n from the console (real server, headless Chromium, failing on console errors)."""

from __future__ import annotations

import time

import httpx
import pytest
from playwright.sync_api import expect

from tests.web.conftest import _checked_page
from tests.web.test_pages import TIMEOUT_MS, shot, wait_run_done

#: A one-point cruise run: it stores the 5 deg SS and TF models the console's engine control uses.
ONE_POINT = {
    "kind": "cruise",
    "schedule_throttle_deg": [5.0],
    "fixed_throttle_deg": 5.0,
    "duration_s": 2.0,
    "controllers": ["gain_scheduled"],
}


def live_state(base: str, rid: str) -> dict:
    return httpx.get(f"{base}/api/runs/{rid}/live").json()


def wait_readout(base: str, rid: str, name: str, target: float, tol: float, timeout_s: float = 60.0) -> float:
    deadline = time.monotonic() + timeout_s
    state: dict = {}
    while time.monotonic() < deadline:
        state = live_state(base, rid)
        value = state["readouts"].get(name, float("nan"))
        if abs(value - target) < tol:
            return value
        time.sleep(0.2)
    run = httpx.get(f"{base}/api/runs/{rid}").json()
    ended = [(e["kind"], e["message"]) for e in run.get("events", [])]
    raise AssertionError(
        f"{name} not within {tol} of {target}: state {state.get('state')}, readouts {state.get('readouts')}, "
        f"run {run.get('status')} ({run.get('reason')}), events {ended}"
    )


@pytest.fixture(scope="module")
def models(server: str) -> dict[str, str]:
    """Model ids by method of the 5 deg point, stored by a cruise run."""
    r = httpx.post(f"{server}/api/runs", json=ONE_POINT)
    assert r.status_code == 201, r.text
    cruise = wait_run_done(server, r.json()["id"], timeout_s=300.0)
    assert cruise["status"] == "succeeded", cruise["reason"]
    return {m["method"]: m["id"] for m in httpx.get(f"{server}/api/models", params={"run_id": cruise["id"]}).json()["items"]}


@pytest.mark.parametrize("size", [(1280, 800), (1920, 1080)])
def test_switch_the_mode_pair_live_from_the_console(browser, server, screenshots, models, size):
    for page, _ in _checked_page(browser, server, *size):
        page.goto("/#/bench")
        page.wait_for_function("window.stats && window.stats.chartsReady", timeout=TIMEOUT_MS)
        page.fill("input[name='realtime_factor']", "2")
        page.select_option("select[name='engine_control.speed_controller']", "gain_scheduled_dob")
        page.fill("input[name='engine_control.schedule_throttle_deg']", "5")
        page.fill("input[name='engine_control.model_ids']", f"{models['ss']}, {models['tf']}")
        page.click("#live-start")
        page.wait_for_function("window.stats.frames >= 3", timeout=60_000)  # the controllers are designed at the start
        rid = page.evaluate("window.stats.runId")
        expect(page.locator("#mode-pair")).to_have_text("Mode pair: n/α")
        expect(page.locator("#engine-mode-select")).to_be_enabled(timeout=TIMEOUT_MS)

        page.select_option("#engine-mode-select", "torque")
        expect(page.locator("#mode-pair")).to_have_text("Mode pair: n/T")
        expect(page.locator("#throttle-input")).to_be_disabled()
        expect(page.locator("#engine-torque-range")).to_contain_text("engine envelope")
        page.fill("#engine-torque-input", "70")
        page.click("#apply-engine-torque")
        wait_readout(server, rid, "engine_torque_nm", 70.0, 0.5)
        assert live_state(server, rid)["demand"]["engine_mode"] == "torque"
        # the greyed throttle shows the controller's live command, not the 5 deg it had before n/T
        page.wait_for_timeout(500)
        shown = float(page.locator("#throttle-input").input_value())
        actual = live_state(server, rid)["readouts"]["throttle_deg"]
        assert abs(shown - actual) < 0.3 and shown > 6.0, (shown, actual)  # 0.3 deg: the plate's lag and the stream's age
        page.fill("#engine-torque-input", "500")  # beyond the envelope: refused in the page, nothing sent
        expect(page.locator("[data-field='engine_torque_nm'] .field-error")).to_contain_text("must be")
        page.wait_for_timeout(1500)  # the charts show the torque step
        shot(page, screenshots, f"bench-mode-nT-{size[0]}")

        page.select_option("#engine-mode-select", "speed")
        expect(page.locator("#mode-pair")).to_have_text("Mode pair: T/n")
        expect(page.locator("#mode-select")).to_have_value("torque")
        page.fill("#setpoint-input", "2100")
        page.click("#apply-setpoint")
        wait_readout(server, rid, "speed_rpm", 2100.0, 2.0)
        page.fill("#load-input", "40")
        page.click("#apply-load")
        page.wait_for_timeout(2000)
        assert abs(live_state(server, rid)["readouts"]["speed_rpm"] - 2100.0) < 5.0  # held under the new load
        shot(page, screenshots, f"bench-mode-Tn-{size[0]}")

        page.click("#live-stop")
        run = wait_run_done(server, rid)
        assert run["status"] == "stopped"
        modes = [e["message"] for e in run["events"] if e["kind"] == "mode"]
        assert [m.split(" -> ")[1].split()[0] for m in modes] == ["n/T", "T/n"], modes
