"""Browser tests of the live display (real server, headless Chromium, failing on console errors):
the channel pickers of the tiles and strip charts, the time window, the y-axis lock, the linked
x-zoom, the layout kept per browser across a reload, and Skip of a live sequence step; screenshots
of the console at 1280 and 1920.

Oracles: the stream's rate (100 Hz by default, ``stream_sample_rate_hz``) fixes how many samples
a window holds (window x rate, within 5 %: the server min/max-decimates each tick's block to an
even count rounded up, a few % more at 10x real time); the decimation bound (1600 points per trace,
``MAX_POINTS_PER_TRACE`` in web/js/livechart.js) whatever the window; a window shown ends at the
newest sample (within five flushes of 0.1 s wall time x the real-time factor, 5 here); a locked y range is
exactly the range at the moment of locking; a skipped sequence step records no stationary point."""

from __future__ import annotations

import httpx
import pytest
from playwright.sync_api import expect

from tests.web.conftest import _checked_page
from tests.web.test_pages import TIMEOUT_MS, shot, wait_run_done

STREAM_HZ = 100.0
MAX_POINTS = 1600


def views(page) -> list[dict]:
    return page.evaluate("window.stats.chartView()")


@pytest.mark.parametrize("size", [(1280, 800), (1920, 1080)])
def test_pickers_window_ylock_linked_zoom_and_layout_after_a_reload(browser, server, screenshots, size):
    for page, _ in _checked_page(browser, server, *size):
        page.goto("/#/bench")
        page.wait_for_function("window.stats && window.stats.chartsReady", timeout=TIMEOUT_MS)
        # tile picker: any streamed channel, with its unit
        page.select_option("#tile-pick-0", "dyno_voltage_v")
        expect(page.locator("#tile-0 .tile-u")).to_have_text("V")
        page.click("#tile-add")
        expect(page.locator("#readouts .tile")).to_have_count(7)
        page.select_option("#tile-pick-6", "boost_pressure_kpa")
        # chart picker: add a channel of another unit to the current chart; title, axis units and legend follow
        page.click("#chart-pick-3 summary")
        page.check("input[name='chart-pick-3-boost_pressure_kpa']")
        page.wait_for_function("window.stats.chartView()[3].traces.length === 2", timeout=TIMEOUT_MS)  # drawn
        v = views(page)[3]
        assert v["channels"] == ["dyno_current_a", "boost_pressure_kpa"]
        assert v["traces"] == ["dyno current [A]", "boost pressure [kPa]"]
        assert page.evaluate("document.getElementById('chart-3')._fullLayout.yaxis.title.text") == "value [A, kPa]"
        page.click("#chart-pick-3 summary")  # closes the list
        # the time window: 1 min
        page.select_option("#window-select", "60")
        # its 600 s (the server's cap) last 120 s: the test stops it first (at 10x a CI run under load saw it end by itself)
        page.fill("input[name='realtime_factor']", "5")
        page.click("#live-start")
        page.wait_for_function("window.stats.frames >= 3 && window.stats.status === 'running'", timeout=TIMEOUT_MS)
        rid = page.evaluate("window.stats.runId")
        page.wait_for_function("window.stats.chartView()[0].xRange[1] > 70", timeout=TIMEOUT_MS)  # > 60 s simulated
        v0, last_t, samples = page.evaluate("[window.stats.chartView()[0], window.stats.lastT, window.stats.chartPoints()[0]]")
        assert v0["xRange"][1] - v0["xRange"][0] == pytest.approx(60.0, abs=1e-6)
        # the window ends at the newest sample, within 0.5 s of wall time (five flushes; the machine is shared) x 5
        assert 0.0 <= last_t - v0["xRange"][1] <= 5 * 0.5, (last_t, v0["xRange"])
        assert samples == pytest.approx(60.0 * STREAM_HZ, rel=0.05)
        assert 0.5 * MAX_POINTS <= v0["drawn"] <= MAX_POINTS, v0["drawn"]  # decimated to the bound, not emptied
        expect(page.locator("#tile-0 .tile-v")).not_to_have_text("—")
        # y-axis lock on the speed chart: a step of the setpoint leaves the locked range as it was
        page.check("#ylock-0")
        locked = page.evaluate("window.stats.chartView()[0].yLock")
        assert locked is not None and locked[1] < 2300.0, locked
        page.fill("#setpoint-input", "2500")
        page.click("#apply-setpoint")
        page.wait_for_function("window.stats.speed > 2480", timeout=TIMEOUT_MS)
        t_fast = page.evaluate("window.stats.lastT")
        page.wait_for_function(f"window.stats.chartView()[0].xRange[1] > {t_fast}", timeout=TIMEOUT_MS)  # drawn since
        assert views(page)[0]["yRange"] == pytest.approx(locked, abs=1e-9)
        # the unlocked torque chart autoranges; linked x-zoom: zooming chart 2 zooms every chart and pauses them
        page.evaluate("Plotly.relayout(document.getElementById('chart-2'), {'xaxis.range': [20, 30]})")
        expect(page.locator("#charts-live")).to_be_visible()
        page.wait_for_function(
            "window.stats.chartView().every((v) => v.xRange[0] === 20 && v.xRange[1] === 30)", timeout=TIMEOUT_MS
        )
        page.wait_for_timeout(500)  # paused: new samples do not move the zoomed charts
        for v in views(page):
            assert v["xRange"] == pytest.approx([20.0, 30.0], abs=1e-9)
        assert views(page)[0]["drawn"] == pytest.approx(10.0 * STREAM_HZ, rel=0.05)  # zoomed in: full resolution
        shot(page, screenshots, f"bench-display-zoomed-{size[0]}")
        page.click("#charts-live")
        expect(page.locator("#charts-live")).to_be_hidden()
        page.wait_for_function("window.stats.chartView().every((v) => v.xRange[1] > 35)", timeout=TIMEOUT_MS)
        box = page.locator("#statusbar").bounding_box()
        assert box is not None and box["height"] >= 27 and box["y"] + box["height"] <= size[1] + 0.5, box
        shot(page, screenshots, f"bench-display-{size[0]}")
        # the layout is kept in this browser: a reload restores tiles, chart channels, window and lock
        saved = page.evaluate("window.stats.layout()")
        page.reload()
        page.wait_for_function(f"window.stats && window.stats.chartsReady && window.stats.runId === {rid!r}", timeout=TIMEOUT_MS)
        assert page.evaluate("window.stats.layout()") == saved
        assert saved["windowS"] == 60 and saved["tiles"][0] == "dyno_voltage_v" and saved["tiles"][6] == "boost_pressure_kpa"
        assert saved["charts"][3]["channels"] == ["dyno_current_a", "boost_pressure_kpa"]
        expect(page.locator("#window-select")).to_have_value("60")
        expect(page.locator("#ylock-0")).to_be_checked()
        expect(page.locator("#tile-pick-0")).to_have_value("dyno_voltage_v")
        page.wait_for_function("window.stats.chartView()[0].drawn > 0", timeout=TIMEOUT_MS)  # drawn after the reload
        assert views(page)[0]["yRange"] == pytest.approx(locked, abs=1e-9)
        # unlocking lets the speed chart autorange again: 2500 rpm is in view
        page.uncheck("#ylock-0")
        page.wait_for_function("window.stats.chartView()[0].yRange[1] > 2490", timeout=TIMEOUT_MS)
        page.click("#layout-reset")
        expect(page.locator("#readouts .tile")).to_have_count(6)
        expect(page.locator("#window-select")).to_have_value("30")
        page.click("#live-stop")
        # up to 600 s of 1 kHz record (5x real time) is written when it ends, after the last checkpoint:
        # a few seconds idle, far more on a loaded 2-core machine (one CI run took more than 30 s)
        assert wait_run_done(server, rid, timeout_s=120.0)["status"] == "stopped"


def test_skip_a_step_of_a_live_sequence(page_and_errors, server, screenshots):
    page, _ = page_and_errors
    page.goto("/#/bench")
    page.wait_for_function("window.stats && window.stats.chartsReady", timeout=TIMEOUT_MS)
    expect(page.locator("#seq-box")).to_be_hidden()  # no sequence, no Skip
    expect(page.locator("#live-skip")).to_be_disabled()
    page.goto("/#/sequences")
    page.wait_for_function("window.sequenceView && window.sequenceView.previewPoints > 5", timeout=TIMEOUT_MS)
    page.fill("input[name='dwell_s-1']", "120")  # step 2 dwells long enough to be skipped
    page.fill("#seq-rtf", "4")
    page.click("#seq-run-live")
    page.wait_for_function("window.stats && window.stats.runId && window.stats.frames >= 1", timeout=TIMEOUT_MS)
    rid = page.evaluate("window.stats.runId")
    progress, skip = page.locator("#seq-progress"), page.locator("#live-skip")
    expect(progress).to_contain_text("step 2/5", timeout=TIMEOUT_MS)
    expect(progress).to_contain_text("(dwell)", timeout=TIMEOUT_MS)
    expect(skip).to_be_enabled()
    # paused: the step's clock stops and Skip waits
    page.click("#live-pause")
    page.wait_for_function("window.stats.state === 'paused'", timeout=TIMEOUT_MS)
    expect(skip).to_be_disabled()
    page.click("#live-pause")
    page.wait_for_function("window.stats.state === 'running'", timeout=TIMEOUT_MS)
    expect(skip).to_be_enabled()
    shot(page, screenshots, "bench-sequence-skip-1280")
    skip.click()
    expect(progress).to_contain_text("step 3/5", timeout=TIMEOUT_MS)
    page.wait_for_function("window.stats.status === 'succeeded'", timeout=60_000)
    expect(skip).to_be_disabled()
    run = wait_run_done(server, rid)
    assert [p["step"] for p in run["summary"]["stationary_points"]] == [1, 3, 4, 5]  # the skipped step recorded none
    # the skip names who did it (the lease holder: "local" without sign-in), in the events and the summary
    assert any(e.get("message", "").startswith("step 2") and e["message"].endswith("skipped by local") for e in run["events"])
    assert [(k["step"], k["by"]) for k in run["summary"]["skipped_steps"]] == [(2, "local")]
    points = httpx.get(f"{server}/api/runs/{rid}/points.csv")
    assert points.status_code == 200 and len(points.text.strip().splitlines()) == 1 + 4
