"""Browser tests of the live session model: explicit start mode, a session that lives on the
server (navigation changes nothing, the session bar on every page), the E-stop from another
page, and the status bar in view (real server, headless Chromium, failing on console errors)."""

from __future__ import annotations

import re
from collections.abc import Iterator

import httpx
import pytest
from playwright.sync_api import expect

from tests.web.conftest import _checked_page
from tests.web.test_pages import (
    TIMEOUT_MS,
    assert_header_fits,
    assert_no_sideways_scroll,
    assert_options_fit,
    overlap,
    shot,
    start_live_session,
    wait_run_done,
)

#: The watchdog of the short-watchdog server [s] and its lease [s].
WATCHDOG_S, LEASE_S = 3.0, 1.0


@pytest.fixture(scope="module")
def short_watchdog_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    from server.testing import start_server, stop_server

    proc, base_url = start_server(
        tmp_path_factory.mktemp("enginebench-watchdog"),
        env={
            "ENGINEBENCH_MAX_WORKERS": "1",
            "ENGINEBENCH_LIVE_LEASE_S": str(LEASE_S),
            "ENGINEBENCH_LIVE_UNATTENDED_STOP_S": str(WATCHDOG_S),
        },
    )
    try:
        yield base_url
    finally:
        stop_server(proc)


def test_start_after_an_off_session_starts_in_speed_control(page_and_errors, server):
    page, _ = page_and_errors
    page.goto("/#/bench")
    page.wait_for_function("window.stats && window.stats.chartsReady", timeout=TIMEOUT_MS)
    page.fill("input[name='realtime_factor']", "4")
    page.select_option("select[name='dyno.mode']", "off")
    expect(page.locator("#start-mode")).to_have_text("Starts in: dyno off, no load")
    page.click("#live-start")
    page.wait_for_function("window.stats.frames >= 2", timeout=TIMEOUT_MS)
    expect(page.locator("#sess-mode")).to_contain_text("dyno off")
    page.click("#live-stop")
    page.wait_for_function("window.stats.status === 'stopped'", timeout=TIMEOUT_MS)
    # the page shows the mode the next Start uses, before Start: speed control, not the last mode
    page.click("#session-setup summary") if not page.locator("#session-setup").get_attribute("open") is not None else None
    expect(page.locator("#start-mode")).to_have_text("Starts in: dyno speed control at 2000 rpm")
    page.click("#live-start")
    page.wait_for_function("window.stats.frames >= 2 && window.stats.status === 'running'", timeout=TIMEOUT_MS)
    rid = page.evaluate("window.stats.runId")
    live = httpx.get(f"{server}/api/runs/{rid}/live").json()
    assert live["demand"]["dyno_mode"] == "speed" and live["demand"]["setpoint_rpm"] == 2000.0
    assert live["transitions"][0]["reason"].startswith("started in dyno speed control at 2000 rpm")
    page.wait_for_timeout(1000)  # 4 s simulated: held at its setpoint, not run up to 2828 rpm without load
    speed = httpx.get(f"{server}/api/runs/{rid}/live").json()["readouts"]["speed_rpm"]
    assert abs(speed - 2000.0) < 20.0, speed
    page.click("#live-stop")
    assert wait_run_done(server, rid)["status"] == "stopped"


@pytest.mark.parametrize("size", [(1280, 800), (1920, 1080)])
def test_history_and_back_longer_than_the_watchdog_then_estop_from_history(browser, short_watchdog_server, screenshots, size):
    base = short_watchdog_server
    for page, _ in _checked_page(browser, base, *size):
        start_live_session(page, realtime_factor=2)
        rid = page.evaluate("window.stats.runId")
        page.click("nav a[data-route='history']")
        page.wait_for_function("window.historyView && window.historyView.loaded", timeout=TIMEOUT_MS)
        bar = page.locator("#session-bar")
        expect(bar).to_be_visible(timeout=TIMEOUT_MS)
        expect(page.locator("#sess-state")).to_have_text("RUNNING")
        page.wait_for_timeout(
            (WATCHDOG_S + 2 * LEASE_S) * 1000
        )  # (not time.sleep: the route guard runs in this process) away from the Bench page for longer than the watchdog
        expect(bar).to_be_visible()
        assert httpx.get(f"{base}/api/runs/{rid}").json()["status"] == "running"
        expect(page.locator("#sess-speed")).to_contain_text("rpm")
        # the status bar is fully in view, above the bottom edge
        box = page.locator("#statusbar").bounding_box()
        assert box is not None and box["height"] >= 27 and box["y"] + box["height"] <= size[1] + 0.5, box
        shot(page, screenshots, f"history-session-bar-{size[0]}")
        # back on the Bench page the console reattaches to the same session
        page.click("nav a[data-route='bench']")
        page.wait_for_function(f"window.stats && window.stats.runId === {rid!r} && window.stats.frames >= 2", timeout=TIMEOUT_MS)
        # E-stop from the History page (Esc): the bench goes to its safe state
        page.click("nav a[data-route='history']")
        page.wait_for_function("window.historyView && window.historyView.loaded", timeout=TIMEOUT_MS)
        expect(page.locator("#sess-state")).to_have_text("RUNNING", timeout=TIMEOUT_MS)
        page.keyboard.press("Escape")
        expect(page.locator("#sess-state")).to_have_text("SAFE STATE (e-stop)", timeout=TIMEOUT_MS)
        live = httpx.get(f"{base}/api/runs/{rid}/live").json()
        assert live["state"] == "safe" and live["safe_cause"] == "e_stopped"
        assert [t["to_state"] for t in live["transitions"]] == ["running", "e_stopped", "safe"]
        assert live["transitions"][1]["by"] == "local"  # the person who sent it (auth off: local)
        shot(page, screenshots, f"history-estop-{size[0]}")
        # nobody holds the lease once the tab closes: the watchdog ends it, as such
        page.context.close()
        run = wait_run_done(base, rid, timeout_s=WATCHDOG_S + 10)
        assert run["status"] == "e_stopped" and "no client held the control lease" in run["reason"], run["reason"]


#: JS: each strip chart's title, legend, axis titles and its own box (bounding boxes), and its legend's entries.
_CHART_PARTS = """() => [...document.querySelectorAll("#chart-grid .chart")].map(c => {
  const box = (q) => { const e = c.querySelector(q); if (!e) return null;
    const b = e.getBoundingClientRect(); return {x: b.x, y: b.y, width: b.width, height: b.height, text: e.textContent}; };
  return {id: c.id, chart: box(".main-svg"), title: box(".gtitle"), legend: box(".legend"), xtitle: box(".xtitle"),
          ytitle: box(".ytitle"), entries: c.querySelectorAll(".legend .traces").length};
})"""


@pytest.mark.parametrize("size", [(1280, 800), (1920, 1080)])
def test_the_console_fits_its_window_nothing_cut_nothing_overlapping(browser, server, screenshots, size):
    for page, _ in _checked_page(browser, server, *size):
        start_live_session(page, realtime_factor=2)
        # the header keeps to one line: the nav and the user and version text side by side, the version unwrapped
        assert_header_fits(page, size[0])
        expect(page.locator("#server-version")).to_have_text(re.compile(r"^v\d+\.\d+\.\d+"))
        assert_no_sideways_scroll(page, "#statusbar")
        page.click("#live-limits summary")  # the live limits' table, open
        assert_no_sideways_scroll(page, "#live-limits, .limits-tbl")
        # while samples arrive, every strip chart keeps its title, its axis titles with units and its legend, the legend
        # clear of the title (a chart drawn before its first samples has no legend entries yet: wait for them)
        page.wait_for_function(
            "[...document.querySelectorAll('#chart-grid .chart')].every(c => c.querySelector('.legend .traces'))",
            timeout=TIMEOUT_MS,
        )
        parts = page.evaluate(_CHART_PARTS)
        assert len(parts) == 6, parts
        for p in parts:
            assert p["title"] and p["title"]["text"] and p["legend"] and p["entries"] >= 1, p
            assert "[s]" in p["xtitle"]["text"] and "[" in p["ytitle"]["text"], p
            assert not overlap(p["title"], p["legend"]), p
            c, lg = p["chart"], p["legend"]
            assert c["x"] <= lg["x"] and lg["x"] + lg["width"] <= c["x"] + c["width"] + 0.5 and lg["y"] >= c["y"], p
        # the session set-up (shown again after Stop) and every select of the console show their options uncut
        page.click("#live-stop")
        page.wait_for_function("window.stats.status === 'stopped'", timeout=TIMEOUT_MS)
        expect(page.locator("#session-setup")).to_have_attribute("open", "")
        assert_options_fit(page, ".panel.controls select, .charts-panel select:not(.tile-pick)")
        assert_no_sideways_scroll(page, "#alarm-list, .panel.controls")
        shot(page, screenshots, f"bench-layout-{size[0]}")
