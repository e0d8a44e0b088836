"""Browser tests of live operation you can trust (issue 10), on the real server in headless
Chromium, failing on console errors: the unload confirmation, Reset greyed until the coast-down
tail is recorded, a clamp episode cleared in the alarm list, tile labels that fit, and the run
view of a sequence with a skipped step (no horizontal scroll at 1280 px)."""

from __future__ import annotations

import time

import httpx
import pytest
from playwright.sync_api import expect

from tests.web.conftest import _checked_page
from tests.web.test_pages import TIMEOUT_MS, shot, start_live_session, wait_run_done


def live_state(base: str, rid: str) -> dict:
    return httpx.get(f"{base}/api/runs/{rid}/live").json()


def wait_live(base: str, rid: str, predicate, timeout_s: float = 30.0) -> dict:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        st = live_state(base, rid)
        if predicate(st):
            return st
        time.sleep(0.1)
    raise AssertionError(f"live state condition not met: {st}")


def test_unload_confirmation_reset_after_the_tail_and_a_cleared_clamp(page_and_errors, server, screenshots):
    page, _ = page_and_errors
    start_live_session(page, realtime_factor=4)
    rid = page.evaluate("window.stats.runId")
    page.fill("#throttle-input", "12")
    page.press("#throttle-input", "Enter")
    wait_live(server, rid, lambda s: s["readouts"].get("dyno_torque_nm", 0.0) > 40.0)
    page.wait_for_timeout(300)  # the stream brings the page the loaded sample

    # dyno off under load: a confirmation, and Cancel leaves the bench as it is
    page.select_option("#mode-select", "off")
    dialog = page.locator("#interlock-dialog")
    expect(dialog).to_be_visible()
    expect(page.locator("#interlock-message")).to_contain_text("Dyno off unloads the engine")
    expect(page.locator("#interlock-message")).to_contain_text("above 10 Nm or 3000 rpm")
    shot(page, screenshots, "bench-interlock-1280")
    page.click("#interlock-cancel")
    expect(dialog).to_be_hidden()
    expect(page.locator("#mode-select")).to_have_value("speed")
    assert live_state(server, rid)["demand"]["dyno_mode"] == "speed"

    # confirmed: the dyno goes off; at 40 deg the engine runs up to the overspeed trip
    page.select_option("#mode-select", "off")
    page.click("#interlock-confirm")
    wait_live(server, rid, lambda s: s["demand"].get("dyno_mode") == "off")
    # with the dyno off its load envelope no longer bounds the throttle: the page's range follows the server's
    page.wait_for_function("Number(document.getElementById('throttle-slider').max) > 40", timeout=TIMEOUT_MS)
    page.fill("#throttle-input", "40")
    page.press("#throttle-input", "Enter")
    st = wait_live(server, rid, lambda s: s["state"] == "safe", timeout_s=30)
    assert "overspeed trip" in st["safe_detail"]

    # Reset is greyed, with the seconds left, until the 10 s tail is recorded
    reset = page.locator("#live-reset")
    expect(page.locator("#safe-panel")).to_be_visible(timeout=TIMEOUT_MS)
    if not live_state(server, rid)["tail_done"]:
        expect(reset).to_be_disabled()
        expect(page.locator("#reset-reason")).to_contain_text("s left")
        assert "coast-down tail is still being recorded" in (reset.get_attribute("title") or "")
    wait_live(server, rid, lambda s: s["tail_done"], timeout_s=30)
    expect(reset).to_be_enabled(timeout=TIMEOUT_MS)
    expect(page.locator("#reset-reason")).to_be_hidden()
    # the dyno braked at its current limit from 6000 rpm; that clamp ended at the safe speed: cleared
    clamps = [a for a in live_state(server, rid)["alarms"] if a["limit"] == "current_clamp"]
    assert clamps and clamps[0]["cleared_time_s"] is not None, clamps
    row = page.locator("#alarm-list tbody tr", has_text="current_clamp").last
    expect(row.locator("td").nth(7)).to_have_text(f"{clamps[0]['cleared_time_s']:.3f}")
    shot(page, screenshots, "bench-safe-cleared-clamp-1280")
    reset.click()
    wait_live(server, rid, lambda s: s["state"] == "running")
    page.click("#live-stop")
    assert wait_run_done(server, rid)["status"] == "stopped"


@pytest.mark.parametrize("size", [(1280, 800), (1920, 1080)])
def test_tile_labels_fit_and_carry_the_full_name(browser, server, screenshots, size):
    for page, _ in _checked_page(browser, server, *size):
        page.goto("/#/bench")
        page.wait_for_function("window.stats && window.stats.chartsReady", timeout=TIMEOUT_MS)
        page.select_option("#tile-pick-0", "manifold_pressure_kpa")
        labels = page.evaluate(
            """() => [...document.querySelectorAll('#readouts .tile')].map(t => {
                const k = t.querySelector('.tile-k');
                return [k.textContent, k.scrollWidth <= k.clientWidth + 1, t.getAttribute('title'),
                        k.getBoundingClientRect().right <= t.getBoundingClientRect().right + 0.5];
            })"""
        )
        assert labels[0][0] == "manifold pressure" and labels[0][2] == "manifold pressure [kPa]"
        for text, fits, title, inside in labels:
            assert fits and inside, (text, size)
            assert title.startswith(text) and title.endswith("]")
        page.evaluate("window.scrollTo(0, 0)")
        shot(page, screenshots, f"bench-tiles-{size[0]}")


@pytest.mark.parametrize("size", [(1280, 800), (1920, 1080)])
def test_the_run_view_lists_skipped_steps_and_fits_the_width(browser, server, screenshots, size):
    steps = [
        {"label": "idle", "setpoint_rpm": 2000.0, "throttle_deg": 5.0, "dwell_s": 1.0, "record_s": 0.5},
        {"label": "long", "setpoint_rpm": 2400.0, "throttle_deg": 8.0, "dwell_s": 60.0, "record_s": 0.5},
        {"label": "last", "setpoint_rpm": 2200.0, "throttle_deg": 6.0, "dwell_s": 1.0, "record_s": 0.5},
    ]
    r = httpx.post(f"{server}/api/runs", json={"kind": "live", "realtime_factor": 10.0, "sequence": steps})
    assert r.status_code == 201, r.text
    rid = r.json()["id"]
    hdr = {"X-Lease-Token": httpx.post(f"{server}/api/runs/{rid}/lease").json()["token"]}
    wait_live(server, rid, lambda s: s["sequence"]["step"] == 2)
    assert httpx.post(f"{server}/api/runs/{rid}/skip", headers=hdr).status_code == 200
    run = wait_run_done(server, rid)
    assert run["status"] == "succeeded", run["reason"]
    for page, _ in _checked_page(browser, server, *size):
        page.goto(f"/#/runs/{rid}")
        table = page.locator("#run-skipped")
        expect(table).to_be_visible(timeout=TIMEOUT_MS)
        cells = table.locator("tbody tr").first.locator("td")
        expect(cells.nth(0)).to_have_text("2")
        expect(cells.nth(1)).to_have_text("long")
        expect(cells.nth(2)).to_have_text(f"{run['summary']['skipped_steps'][0]['time_s']:.3f}")
        expect(cells.nth(3)).to_have_text("local")
        expect(page.locator("#run-transitions")).to_contain_text("2 of 3 steps completed, 1 skipped")
        # the summary table does not repeat them as JSON
        expect(page.locator(".summary")).not_to_contain_text("skipped")
        width = page.evaluate("document.documentElement.scrollWidth")
        assert width <= size[0], f"the run view is {width - size[0]} px too wide at {size[0]}"
        # the stationary points and the alarms wrap their cells: no column hidden behind a sideways scroll
        # (found in review: the Acknowledged column was off-screen at 1280, the points table cut at 1920)
        for box in ("#run-points", "#run-alarms"):
            if page.locator(box).count():
                over = page.evaluate(
                    f"(() => {{ const e = document.querySelector('{box}'); return e.scrollWidth - e.clientWidth; }})()"
                )
                assert over <= 1, f"{box} scrolls sideways by {over} px at {size[0]}"
        # ... and break an identifier only after an underscore, never inside a word (found in review:
        # "emergency_sto p", "speed_measured_rp m"): each text piece of an alarm cell is on one line
        split = page.evaluate(
            r"""() => [...document.querySelectorAll('#run-alarms td')].flatMap(td => {
                 const w = document.createTreeWalker(td, NodeFilter.SHOW_TEXT), out = [];
                 for (let n = w.nextNode(); n; n = w.nextNode()) {
                   const r = document.createRange(); r.selectNodeContents(n);
                   const lines = new Set([...r.getClientRects()].map(x => Math.round(x.top)));
                   if (lines.size > 1 && !/\s/.test(n.textContent.trim())) out.push(n.textContent);
                 }
                 return out; })"""
        )
        assert not split, f"words broken inside at {size[0]}: {split}"
        shot(page, screenshots, f"run-sequence-skipped-{size[0]}")
