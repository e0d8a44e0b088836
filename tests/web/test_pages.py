"""End-to-end browser flows against a real server: live console, trip, batch run, history/compare/export, errors."""

from __future__ import annotations

import re
import time

import httpx
import pytest
from playwright.sync_api import expect

TIMEOUT_MS = 45_000  # a wait, not a timing: a loaded 2-core machine (load 25 in one CI run) needed more than 20 s to load a page


def shot(page, screenshots, name: str) -> None:
    # the bench console is laid out to fit the viewport (sticky status bar); other pages scroll
    page.screenshot(path=str(screenshots / f"{name}.png"), full_page=not name.startswith("bench"))


#: JS: the visible elements matching a selector whose content is wider than their box (they scroll or clip sideways).
_TOO_WIDE = """sel => [...document.querySelectorAll(sel)].filter(e => e.getClientRects().length && e.scrollWidth > e.clientWidth)
    .map(e => `${e.id || e.getAttribute('name') || e.className || e.tagName}: scrollWidth ${e.scrollWidth} > clientWidth ${e.clientWidth}`)"""
#: JS: the options of the visible selects matching a selector whose text is wider than the select shows
#: (its width less the padding and the drop-down arrow, ARROW_PX), measured in the select's font.
_CUT_OPTIONS = """([sel, arrowPx]) => {
  const ctx = document.createElement("canvas").getContext("2d");
  return [...document.querySelectorAll(sel)].filter(s => s.getClientRects().length).flatMap(s => {
    const cs = getComputedStyle(s);
    ctx.font = `${cs.fontWeight} ${cs.fontSize} ${cs.fontFamily}`;
    const room = s.clientWidth - parseFloat(cs.paddingLeft) - parseFloat(cs.paddingRight) - arrowPx;
    return [...s.options].map(o => [o.text, ctx.measureText(o.text).width]).filter(([, w]) => w > room)
      .map(([t, w]) => `${s.id || s.name}: "${t}" is ${w.toFixed(0)} px, the select shows ${room.toFixed(0)} px`);
  });
}"""
#: Room a select's drop-down arrow takes in Chromium [px]: an allowance, not a measured width.
ARROW_PX = 20


def assert_no_sideways_scroll(page, selector: str) -> None:
    """Every visible element matching ``selector`` (at least one) fits its content without scrolling sideways."""
    assert page.locator(selector).count(), f"nothing matches {selector}"
    too_wide = page.evaluate(_TOO_WIDE, selector)
    assert not too_wide, too_wide


def assert_options_fit(page, selector: str) -> None:
    """Every option of every visible select matching ``selector`` (at least one) is shown uncut when chosen."""
    assert page.locator(selector).count(), f"nothing matches {selector}"
    cut = page.evaluate(_CUT_OPTIONS, [selector, ARROW_PX])
    assert not cut, cut


def overlap(a: dict, b: dict) -> bool:
    """Whether two bounding boxes (x, y, width, height) share any area."""
    return (
        a["x"] < b["x"] + b["width"]
        and b["x"] < a["x"] + a["width"]
        and a["y"] < b["y"] + b["height"]
        and b["y"] < a["y"] + a["height"]
    )


#: JS: every visible plotly plot's drawn title, axis titles and legend boxes (page coordinates) and texts.
_PLOT_LABELS = r"""() => [...document.querySelectorAll(".js-plotly-plot")].filter(d => d.getClientRects().length).map(d => {
  const box = (e) => { if (!e) return null; const r = e.getBoundingClientRect();
    return r.width > 0 ? { x: r.left, y: r.top, width: r.width, height: r.height } : null; };
  const text = (sel) => { const e = d.querySelector(sel); return e ? e.textContent.trim() : ""; };
  const axisTitles = (re) => [...d.querySelectorAll("text")].filter(e => re.test(e.getAttribute("class")) && e.textContent.trim());
  const xs = axisTitles(/^x\d*title$/), ys = axisTitles(/^y\d*title$/);
  return { id: d.id || d.parentNode.id || d.className, title: text(".gtitle"),
    xTitles: xs.map(e => e.textContent.trim()), yTitles: ys.map(e => e.textContent.trim()),
    titleBox: box(d.querySelector(".gtitle")), xTitleBoxes: xs.map(box),
    legendBox: box(d.querySelector(".legend rect.bg")), legendItems: d.querySelectorAll(".legend .traces").length };
})"""
#: An axis title names its unit in brackets or parentheses: "time [s]", "gain (dB)".
_UNIT = re.compile(r"[\[(][^\])]+[\])]")


def plot_label_faults(page) -> list[str]:
    """What is wrong with the labels of every visible plotly plot on the page (at least one plot).

    Each plot needs a title, x and y axis titles naming their units and a legend with entries, and the
    legend's box must not share any area with the title's box or the x-axis title's box.
    """
    plots = page.evaluate(_PLOT_LABELS)
    assert plots, "no plotly plot is shown"
    faults = []
    for p in plots:
        where = f"{p['id']} ({p['title'] or 'untitled'!r})"
        faults += [f"{where}: no {what}" for what in ("title", "xTitles", "yTitles") if not p[what]]
        faults += [f"{where}: axis title {t!r} names no unit" for t in p["xTitles"] + p["yTitles"] if not _UNIT.search(t)]
        if not p["legendBox"] or not p["legendItems"]:
            faults.append(f"{where}: no legend")
            continue
        for what, other in [("title", p["titleBox"])] + [("x-axis title", b) for b in p["xTitleBoxes"]]:
            if other and overlap(p["legendBox"], other):
                faults.append(f"{where}: legend {p['legendBox']} overlaps the {what} {other}")
    return faults


def assert_plots_legible(page, name: str, screenshots=None) -> None:
    """At 1280 x 800 and at 1920 x 1080 (the page resized, plotly redrawn): every plot's labels are there, legends clear of titles.

    The page's own size is restored afterwards; with ``screenshots`` a full-page shot ``{name}-{width}`` is taken at each size.
    """
    size = page.viewport_size
    faults = []
    for width, height in ((1280, 800), (1920, 1080)):
        page.set_viewport_size({"width": width, "height": height})
        # redraw every plot at its new width now (plotly's own resize handler is debounced)
        page.evaluate(
            "Promise.all([...document.querySelectorAll('.js-plotly-plot')].filter(d => d.getClientRects().length)"
            ".map(d => Plotly.Plots.resize(d)))"
        )
        page.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
        faults += [f"{width}x{height} {f}" for f in plot_label_faults(page)]
        if screenshots is not None:
            page.evaluate("window.scrollTo(0, 0)")
            page.screenshot(path=str(screenshots / f"{name}-{width}.png"), full_page=True)
    page.set_viewport_size(size)
    assert not faults, f"{name}:\n" + "\n".join(faults)


def assert_header_fits(page, width_px: int) -> None:
    """The header's nav and its right-hand part (user, version) lie side by side in the window, the version on one line."""
    nav, right, version = (page.locator(q).bounding_box() for q in ("nav", ".top-right", "#server-version"))
    assert nav and right and version
    assert not overlap(nav, right) and right["x"] + right["width"] <= width_px, (nav, right)
    assert version["height"] <= 1.5 * 11, version  # one line of its 11 px font
    assert_no_sideways_scroll(page, ".topbar, .top-right")


def wait_run_done(base_url: str, run_id: str, timeout_s: float = 30.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        run = httpx.get(f"{base_url}/api/runs/{run_id}").json()
        if run["status"] not in ("queued", "running"):
            return run
        time.sleep(0.2)
    raise TimeoutError(run_id)


def start_live_session(page, realtime_factor: float) -> None:
    """Open the console, start a session at ``realtime_factor`` and wait for its first frames."""
    page.goto("/#/bench")
    page.wait_for_function("window.stats && window.stats.chartsReady", timeout=TIMEOUT_MS)
    page.fill("input[name='realtime_factor']", str(realtime_factor))
    page.click("#live-start")
    page.wait_for_function("window.stats.frames >= 3", timeout=TIMEOUT_MS)


def bench_run(base_url: str, label: str, throttle_deg: float) -> str:
    doc = {"kind": "bench", "label": label, "duration_s": 2.0, "throttle": {"type": "constant", "value_deg": throttle_deg}}
    r = httpx.post(f"{base_url}/api/runs", json=doc)
    assert r.status_code == 201, r.text
    return r.json()["id"]


def test_every_page_renders(page_and_errors, wide_page, screenshots):
    for page, suffix in ((page_and_errors[0], "1280"), (wide_page[0], "1920")):
        for route in ("bench", "bench/batch", "history", "identify", "validate", "cruise", "paper"):
            page.goto(f"/#/{route}")
            expect(page.locator("nav a.active")).to_have_count(1)
            if route == "bench":
                page.wait_for_function("window.stats && window.stats.chartsReady === true", timeout=TIMEOUT_MS)
            elif route in ("identify", "validate", "cruise", "paper"):
                page.wait_for_function(f"window.kindView && window.kindView.page === {route!r}", timeout=TIMEOUT_MS)
            elif route == "history":
                page.wait_for_function("window.historyView && window.historyView.loaded", timeout=TIMEOUT_MS)
            if route in ("bench", "identify", "validate", "cruise"):
                assert_no_sideways_scroll(page, "#main .unit-suffix")  # a unit beside its input is never cut
            shot(page, screenshots, f"{route.replace('/', '-')}-{suffix}")
    page = page_and_errors[0]
    # a kind the server does not offer shows the notice instead of a Run button
    meta = page.evaluate("fetch('/api/meta').then(r => r.json())")
    for route, kind in (("validate", "validation"), ("cruise", "cruise"), ("paper", "paper"), ("identify", "identification")):
        page.goto(f"/#/{route}")
        page.wait_for_function(f"window.kindView && window.kindView.page === {route!r}", timeout=TIMEOUT_MS)
        if kind in meta["run_kinds"]:
            expect(page.locator("#kind-run")).to_be_visible()
        else:
            expect(page.locator("#kind-unavailable")).to_contain_text("not available on this server yet", ignore_case=True)
            expect(page.locator("#kind-run")).to_have_count(0)
    page.goto("/#/identify")
    page.wait_for_function("window.kindView && window.kindView.previewPoints > 100", timeout=TIMEOUT_MS)


def test_live_session_throttle_moves_speed(page_and_errors, screenshots):
    page, _ = page_and_errors
    page.goto("/#/bench")
    page.wait_for_function("window.stats && window.stats.chartsReady", timeout=TIMEOUT_MS)
    page.fill("#live-start >> xpath=ancestor::section//input[@name='realtime_factor']", "2")
    page.click("#live-start")
    page.wait_for_function("window.stats.frames >= 5 && window.stats.chartPoints()[0] > 50", timeout=TIMEOUT_MS)
    expect(page.locator("#estop")).to_be_enabled()
    first_points = page.evaluate("window.stats.chartPoints()[0]")
    speed0 = page.evaluate("window.stats.speed")
    # let the dyno absorb a fixed load and open the throttle: the engine accelerates (to ~3000 rpm, well
    # inside the dyno's 96 V envelope: 10 Nm at 14 deg would run it past 3600 rpm into a dyno-voltage trip)
    page.select_option("#mode-select", "torque")
    page.fill("#load-input", "40")
    page.click("#apply-load")
    page.fill("#throttle-input", "8")
    page.press("#throttle-input", "Enter")
    page.wait_for_function(f"Math.abs(window.stats.speed - {speed0}) > 150", timeout=TIMEOUT_MS)
    page.wait_for_function(f"window.stats.chartPoints()[0] > {first_points}", timeout=TIMEOUT_MS)
    assert page.locator("#sb-mode").inner_text() == "torque"
    # zoom pauses the charts; Live resumes them
    page.evaluate("Plotly.relayout(document.getElementById('chart-0'), {'xaxis.range': [0, 1]})")
    expect(page.locator("#charts-live")).to_be_visible()
    shot(page, screenshots, "bench-live-running")
    page.click("#charts-live")
    expect(page.locator("#charts-live")).to_be_hidden()
    # slider nudges via keyboard shortcut
    page.locator("body").press("]")
    page.wait_for_function("Number(document.getElementById('throttle-slider').value) === 9", timeout=TIMEOUT_MS)
    # Esc is the emergency stop: the safe state, recorded, until the operator ends the session
    page.keyboard.press("Escape")
    page.wait_for_function("window.stats.state === 'safe'", timeout=TIMEOUT_MS)
    expect(page.locator("#safe-panel")).to_contain_text("EMERGENCY STOP")
    shot(page, screenshots, "bench-live-estopped")
    page.click("#live-stop")
    page.wait_for_function("window.stats.status === 'e_stopped'", timeout=TIMEOUT_MS)
    expect(page.locator("#session-info")).to_contain_text("e_stopped")


def test_trip_alarm_list_coast_down_acknowledge_and_reset(page_and_errors, wide_page, server, screenshots):
    for page, suffix in ((page_and_errors[0], "1280"), (wide_page[0], "1920")):
        start_live_session(page, realtime_factor=4)
        rid = page.evaluate("window.stats.runId")
        page.select_option("#mode-select", "off")
        page.click("#interlock-confirm")  # the dyno absorbs ~30 Nm: unloading it needs the operator's confirmation
        # with the dyno off its load envelope no longer bounds the throttle: the page's range follows the server's
        page.wait_for_function("Number(document.getElementById('throttle-slider').max) > 30", timeout=TIMEOUT_MS)
        page.fill("#throttle-input", "30")
        page.press("#throttle-input", "Enter")
        page.wait_for_function("window.stats.state === 'safe'", timeout=TIMEOUT_MS)
        expect(page.locator("#banner")).to_contain_text("SAFE STATE")
        expect(page.locator("#safe-panel")).to_contain_text("overspeed trip")
        expect(page.locator("#alarm-list tbody tr.lvl-trip")).to_have_count(1)
        expect(page.locator("#alarm-list tbody tr.lvl-warning").first).to_contain_text("overspeed")
        expect(page.locator("#sess-state")).to_contain_text("SAFE STATE")
        expect(page.locator("#throttle-input")).to_be_disabled()  # no commands in the safe state
        # the coast-down keeps recording: the speed falls below the trip level while still in the safe state
        page.wait_for_function("window.stats.speed !== null && window.stats.speed < 2000", timeout=TIMEOUT_MS)
        assert_no_sideways_scroll(page, "#alarm-list")  # the alarm list wraps its cells, at 1280 too
        # acknowledged by whom at what session time, as the list's other times (the wall clock is the cell's title):
        # still no sideways scrolling
        page.click("#alarm-ack")
        ack = page.locator("#alarm-list tbody tr").first.locator("td").last
        expect(ack).to_have_text(re.compile(r"^local at \d+\.\d{3} s$"))
        expect(ack).to_have_attribute("title", re.compile(r"^acknowledged .* \(\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\+00:00\)$"))
        assert_no_sideways_scroll(page, "#alarm-list")
        shot(page, screenshots, f"bench-alarms-{suffix}")
        page.click("#live-reset")  # enabled once the coast-down tail is recorded (10 s at 4x: 2.5 s)
        page.wait_for_function("window.stats.state === 'running'", timeout=TIMEOUT_MS)
        # the reset puts the dyno in speed control with the throttle closed: the controls say so, not "off"
        expect(page.locator("#mode-select")).to_have_value("speed")
        expect(page.locator("#throttle-input")).to_have_value("0")
        expect(page.locator("#alarm-list tbody tr.unacked")).to_have_count(0)
        assert_no_sideways_scroll(page, "#alarm-list")
        expect(page.locator("#banner")).to_be_hidden()
        expect(page.locator("#throttle-input")).to_be_enabled()
        # near the 1000 rpm safe speed 6 deg would be more torque than the dyno's 450 A can absorb (a dyno_current trip)
        page.fill("#throttle-input", "3")
        page.press("#throttle-input", "Enter")
        frames = page.evaluate("window.stats.frames")
        page.wait_for_function(f"window.stats.frames > {frames + 3}", timeout=TIMEOUT_MS)
        shot(page, screenshots, f"bench-reset-{suffix}")
        page.click("#live-stop")
        page.wait_for_function("window.stats.status === 'stopped'", timeout=TIMEOUT_MS)
        run = wait_run_done(server, rid)
        assert run["status"] == "stopped"
        assert [a["level"] for a in run["summary"]["alarms"]][:2] == ["warning", "trip"]
        reset_s = next(
            t["time_s"] for t in run["summary"]["transitions"] if (t["from_state"], t["to_state"]) == ("safe", "running")
        )
        assert all(a["acknowledged_by"] == "local" for a in run["summary"]["alarms"] if a["time_s"] <= reset_s)


def test_batch_run_shows_summary(page_and_errors, screenshots):
    page, _ = page_and_errors
    page.goto("/#/bench/batch")
    page.fill("[data-field='label'] input", "ui batch chirp")
    page.fill("[data-field='duration_s'] input", "4")
    page.fill("[data-field='throttle.duration_s'] input", "3")
    page.click("#batch-run")
    page.wait_for_url("**/#/runs/*", timeout=TIMEOUT_MS)
    page.wait_for_function("window.runView && window.runView.status === 'succeeded' && window.runView.plotted", timeout=30_000)
    expect(page.locator("#run-summary table")).to_contain_text("final speed")
    expect(page.locator("#run-status")).to_contain_text("succeeded")
    assert page.evaluate("document.getElementById('plot-speed').data.length") >= 2
    expect(page.locator("#export-csv")).to_be_visible()
    shot(page, screenshots, "run-view")
    assert_plots_legible(page, "run-view-plots", screenshots)


def test_bad_input_error_next_to_field(page_and_errors, screenshots):
    page, errors = page_and_errors
    page.goto("/#/bench/batch")
    end_hz = page.locator("[data-field='throttle.end_hz']")
    end_hz.locator("input").fill("600")
    expect(end_hz.locator(".field-error")).to_contain_text("500")
    n_runs = page.evaluate("fetch('/api/runs').then(r => r.json()).then(j => j.total)")
    page.click("#batch-run")  # blocked client-side: nothing is submitted
    expect(end_hz).to_have_class("field invalid")
    assert page.evaluate("fetch('/api/runs').then(r => r.json()).then(j => j.total)") == n_runs
    shot(page, screenshots, "batch-client-error")
    # the server's own 422 (client checks bypassed) lands next to the same field, in words
    page.evaluate("window.EB_SKIP_CLIENT_VALIDATION = true")
    with page.expect_response(lambda r: r.url.endswith("/api/runs") and r.request.method == "POST") as resp:
        page.click("#batch-run")
    assert resp.value.status == 422
    assert resp.value.json()["error"]["field"] == "throttle.end_hz"
    expect(end_hz.locator(".field-error")).to_contain_text("500")
    expect(page.locator("#batch-form .form-error").first).to_be_empty()
    shot(page, screenshots, "batch-server-error")
    # Chromium logs every 4xx response as a resource error; this 422 is the expected answer
    errors[:] = [e for e in errors if "422" not in e]


def test_history_compare_and_export(page_and_errors, server, screenshots):
    page, _ = page_and_errors
    ids = [bench_run(server, "hist-compare A", 5.0), bench_run(server, "hist-compare B", 9.0)]
    for i in ids:
        assert wait_run_done(server, i)["status"] == "succeeded"
    page.goto("/#/history")
    page.wait_for_function("window.historyView && window.historyView.loaded", timeout=TIMEOUT_MS)
    page.select_option("#filter-kind", "bench")
    page.fill("#filter-q", "hist-compare")
    page.wait_for_function("document.querySelectorAll('#history-rows tr[data-id]').length === 2", timeout=TIMEOUT_MS)
    # label editing
    row = page.locator(f"#history-rows tr[data-id='{ids[0]}']")
    row.locator(".edit-label").click()
    row.locator(".label-input").fill("hist-compare A (edited)")
    row.locator(".label-input").press("Enter")
    expect(row.locator(".label-text")).to_have_text("hist-compare A (edited)")
    assert httpx.get(f"{server}/api/runs/{ids[0]}").json()["label"] == "hist-compare A (edited)"
    for i in ids:
        page.check(f"#history-rows tr[data-id='{i}'] input.sel")
    shot(page, screenshots, "history")
    # export CSV of one run: the download starts with the header
    with page.expect_download() as dl:
        row.locator("a", has_text="CSV").click()
    path = dl.value.path()
    with open(path, encoding="utf-8") as f:
        header = f.readline()
    assert header.startswith("time_s [s],speed_rpm [rpm]")
    page.click("#compare-btn")
    page.wait_for_function("window.compareView && window.compareView.loaded", timeout=TIMEOUT_MS)
    assert page.evaluate("document.getElementById('cmp-speed_rpm').data.length") == 2
    page.check("#ch-dyno_current_a")
    page.wait_for_function(
        "window.compareView.loaded && window.compareView.channels.includes('dyno_current_a')", timeout=TIMEOUT_MS
    )
    page.wait_for_function(
        "document.getElementById('cmp-dyno_current_a') && document.getElementById('cmp-dyno_current_a').data.length === 2",
        timeout=TIMEOUT_MS,
    )
    # one x zoom for all charts
    page.evaluate("Plotly.relayout(document.getElementById('cmp-speed_rpm'), {'xaxis.range': [0.5, 1.5]})")
    page.wait_for_function(
        "(document.getElementById('cmp-dyno_current_a').layout.xaxis.range || [])[0] === 0.5", timeout=TIMEOUT_MS
    )
    # the difference trace: run B minus run A on the right axis
    page.check("#compare-diff")
    page.wait_for_function("window.compareView.loaded && window.compareView.diff", timeout=TIMEOUT_MS)
    traces = page.evaluate("document.getElementById('cmp-engine_torque_nm').data.map(t => [t.name, t.yaxis || 'y'])")
    assert len(traces) == 3 and traces[2][1] == "y2" and " − " in traces[2][0]
    # 9 deg against 5 deg: the difference of engine torque is positive once both have settled
    diff_late = page.evaluate(
        "(() => { const y = document.getElementById('cmp-engine_torque_nm').data[2].y;"
        " return y.slice(Math.floor(y.length / 2)).filter(Number.isFinite); })()"
    )
    assert diff_late and min(diff_late) > 5.0
    shot(page, screenshots, "compare")
    assert_plots_legible(page, "compare-plots", screenshots)
    # deep link + reload restores the view
    page.reload()
    page.wait_for_function(
        "window.compareView && window.compareView.loaded && window.compareView.channels.includes('dyno_current_a')",
        timeout=TIMEOUT_MS,
    )


def test_compare_runs_of_a_kind_without_bench_channels(page_and_errors, server):
    """Two identification runs: their own channels (the reconstructed torque) are offered and drawn."""
    page, _ = page_and_errors
    ids = []
    for thr in (5.0, 6.0):
        doc = {"kind": "identification", "throttle_deg": thr, "methods": ["ss"], "validation": ["chirp"]}
        r = httpx.post(f"{server}/api/runs", json=doc)
        assert r.status_code == 201, r.text
        ids.append(r.json()["id"])
    for i in ids:
        assert wait_run_done(server, i, timeout_s=90)["status"] == "succeeded"
    page.goto(f"/#/compare?ids={','.join(ids)}&ch=torque_reconstructed_nm")
    page.wait_for_function("window.compareView && window.compareView.loaded", timeout=TIMEOUT_MS)
    lengths = page.evaluate("document.getElementById('cmp-torque_reconstructed_nm').data.map(t => t.x.length)")
    assert len(lengths) == 2 and min(lengths) > 100
    assert page.locator("#ch-torque_reconstructed_nm").is_checked()


@pytest.mark.parametrize("route", ["#/runs/doesnotexist", "#/nowhere"])
def test_unknown_pages_are_handled(page_and_errors, route):
    page, errors = page_and_errors
    page.goto("/" + route)
    expect(page.locator("main h1, main h2").first).to_be_visible()
    # a 404 fetch is logged by Chromium as a resource error; that is the expected answer here
    errors[:] = [e for e in errors if "404" not in e]


def test_console_takes_over_a_session_it_did_not_start(page_and_errors, server, screenshots):
    page, _ = page_and_errors
    rid = httpx.post(f"{server}/api/runs", json={"kind": "live", "realtime_factor": 2.0, "label": "script session"}).json()["id"]
    page.goto("/#/bench")
    item = page.locator("#other-sessions li", has_text="script session")
    expect(item).to_be_visible(timeout=TIMEOUT_MS)
    expect(page.locator("#sb-conn")).to_contain_text("live session(s)", timeout=TIMEOUT_MS)
    shot(page, screenshots, "bench-other-sessions")
    item.get_by_role("button", name="Take control").click()
    page.wait_for_function("window.stats.frames >= 3", timeout=TIMEOUT_MS)
    expect(page.locator("#live-stop")).to_be_enabled()
    # bumpless: torque control takes over at the dyno's present torque, not at 0 Nm; at 5 deg and
    # 2000 rpm that is T_e - B w = 49.6 - 0.089 * 209.4 = 30.9 Nm (the shaft's friction takes the rest)
    page.select_option("#mode-select", "torque")
    assert 29.0 < float(page.input_value("#load-input")) < 33.0
    page.wait_for_function("document.getElementById('sb-mode').textContent === 'torque'", timeout=TIMEOUT_MS)
    speed = page.evaluate("window.stats.speed")
    assert abs(speed - 2000.0) < 50.0, speed
    page.click("#live-stop")
    assert wait_run_done(server, rid)["status"] == "stopped"


def test_stale_invalid_setpoint_does_not_block_a_new_session(page_and_errors):
    page, _ = page_and_errors
    start_live_session(page, realtime_factor=4)
    page.fill("#setpoint-input", "-100")
    page.press("#setpoint-input", "Enter")  # refused next to the field, never sent
    page.select_option("#mode-select", "torque")
    page.click("#live-stop")
    page.wait_for_function("window.stats.status === 'stopped'", timeout=TIMEOUT_MS)
    page.click("#live-start")
    page.wait_for_function("window.stats.status === 'running' && window.stats.frames >= 2", timeout=TIMEOUT_MS)
    expect(page.locator("#session-msg")).to_have_text("")
    page.click("#live-stop")
    page.wait_for_function("window.stats.status === 'stopped'", timeout=TIMEOUT_MS)


def test_phone_width_pages_do_not_scroll_sideways(phone_page, screenshots):
    page, _ = phone_page
    for route in ("bench", "history", "identify", "paper"):
        page.goto(f"/#/{route}")
        page.wait_for_load_state("networkidle")
        width = page.evaluate("document.documentElement.scrollWidth")
        assert width <= 390, (route, width)
        expect(page.locator("nav a.active")).to_be_attached()
        shot(page, screenshots, f"phone-{route}")


def test_run_view_actions_for_live_and_finished_runs(page_and_errors, server):
    page, _ = page_and_errors
    rid = httpx.post(f"{server}/api/runs", json={"kind": "live", "realtime_factor": 2.0, "label": "run-view live"}).json()["id"]
    page.goto(f"/#/runs/{rid}")
    page.wait_for_function("window.runView && window.runView.status === 'running'", timeout=TIMEOUT_MS)
    # a live session is stopped, not cancelled, and is not rerun (that would start a session nobody controls)
    for hidden in ("#run-cancel", "#run-rerun", "#run-delete"):
        expect(page.locator(hidden)).to_be_hidden()
    expect(page.locator("#run-console")).to_have_attribute("href", "#/bench")
    expect(page.locator("#run-stop")).to_be_visible()
    with page.expect_response(lambda r: r.url.endswith(f"/api/runs/{rid}/stop"), timeout=TIMEOUT_MS) as resp:
        page.click("#run-stop")
    assert resp.value.status == 202, resp.value.text()
    run = wait_run_done(server, rid)
    assert run["status"] == "stopped" and run["reason"].startswith("stopped by local"), run[
        "reason"
    ]  # nobody held the lease: the person (auth off: local)
    expect(page.locator("#run-stop")).to_be_hidden(timeout=TIMEOUT_MS)
    # a finished run can be deleted, after a confirmation
    page.once("dialog", lambda d: d.accept())
    page.click("#run-delete")
    page.wait_for_url("**/#/history", timeout=TIMEOUT_MS)
    assert httpx.get(f"{server}/api/runs/{rid}").status_code == 404


def test_api_docs_render_without_a_cdn(page_and_errors, screenshots):
    page, _ = page_and_errors  # the fixture aborts, and fails on, any request off 127.0.0.1
    page.goto("/docs")
    expect(page.locator(".swagger-ui .info .title")).to_contain_text("EngineBench", timeout=TIMEOUT_MS)
    expect(page.locator(".opblock-summary-path", has_text="/api/runs").first).to_be_visible()
    expect(page.locator(".opblock-summary-path", has_text="/api/runs/{run_id}/signals").first).to_be_visible()
    page.wait_for_load_state("networkidle")  # everything the page fetches has been fetched (and checked by the fixture)
    shot(page, screenshots, "api-docs")
