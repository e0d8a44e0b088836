"""Browser test of the sequence editor: build a sequence (add, remove, reorder, a refused
cell), run it live, and see its stationary-point table in the run view (real server,
headless Chromium, failing on console errors); screenshots at 1280 and 1920.  The editor's
bounds and mode lists are the published step schemas' (read here in Python as the oracle)."""

from __future__ import annotations

import re
from typing import Any

import httpx
from playwright.sync_api import Route, expect

from tests.web.test_pages import TIMEOUT_MS, assert_no_sideways_scroll, assert_options_fit, shot


def test_build_a_sequence_run_it_live_and_see_the_stationary_points(page_and_errors, wide_page, screenshots):
    for page, suffix in ((page_and_errors[0], "1280"), (wide_page[0], "1920")):
        page.goto("/#/sequences")
        page.wait_for_function("window.sequenceView && window.sequenceView.previewPoints > 5", timeout=TIMEOUT_MS)
        rows = page.locator("#seq-table tbody tr")
        expect(rows).to_have_count(5)  # the speed-sweep preset
        # the table fits the page (its cells shrink, headers wrap): no sideways scrolling, every value and mode uncut
        assert_no_sideways_scroll(page, "#seq-table-box, #seq-table input")
        assert_options_fit(page, "#seq-table select")
        headers = page.locator("#seq-table thead th").all_inner_texts()
        assert all(re.search(r"\[[^\]]+\]$", h) for h in headers[4:-1]), headers  # units in the headers
        page.click("#seq-add")
        expect(rows).to_have_count(6)
        rows.nth(5).get_by_title("remove").click()
        expect(rows).to_have_count(5)
        # reorder: step 1 down and back up
        rows.nth(0).get_by_title("move down").click()
        expect(page.locator("input[name='setpoint_rpm-1']")).to_have_value("1500")
        rows.nth(1).get_by_title("move up").click()
        expect(page.locator("input[name='setpoint_rpm-0']")).to_have_value("1500")
        # a cell out of range is refused in place and blocks both runs
        page.fill("input[name='record_s-2']", "9")
        expect(page.locator("input[name='record_s-2']")).to_have_class("cell-invalid")
        expect(page.locator("input[name='record_s-2']")).to_have_attribute("title", "must not exceed the dwell")
        expect(page.locator("#seq-run-live")).to_be_disabled()
        expect(page.locator("#seq-msg")).to_contain_text("1 cell(s) need fixing")
        shot(page, screenshots, f"sequence-editor-invalid-{suffix}")
        page.fill("input[name='record_s-2']", "1")
        expect(page.locator("#seq-run-live")).to_be_enabled()
        page.fill("input[name='setpoint_rpm-4']", "3200")
        page.wait_for_timeout(200)
        shot(page, screenshots, f"sequence-editor-{suffix}")
        page.click("#seq-save")
        expect(page.locator("#seq-load option", has_text="speed sweep")).to_have_count(1)
        page.fill("#seq-rtf", "20")
        page.click("#seq-run-live")
        page.wait_for_function("window.stats && window.stats.runId && window.stats.frames >= 1", timeout=TIMEOUT_MS)
        page.wait_for_function("window.stats.status === 'succeeded'", timeout=60_000)
        page.click("#session-info a")
        table = page.locator("#run-points tbody tr")
        expect(table).to_have_count(5, timeout=TIMEOUT_MS)
        expect(table.nth(4)).to_contain_text("3500 rpm")  # the preset's label; its setpoint was edited to 3200 rpm
        speed = float(table.nth(4).locator("td").nth(3).inner_text().split("±")[0])
        assert abs(speed - 3200.0) <= 5.0, speed  # within the settle band of the edited setpoint
        page.wait_for_timeout(800)
        shot(page, screenshots, f"sequence-run-{suffix}")


def test_steps_take_every_mode_pair_and_the_batch_document_carries_the_engine_control(page_and_errors, server, screenshots):
    """An engine mode per step (n/T, T/n), a refused pair in place, and a batch run the server accepts."""
    import httpx

    page = page_and_errors[0]
    page.goto("/#/sequences")
    page.wait_for_function("window.sequenceView && window.sequenceView.previewPoints > 5", timeout=TIMEOUT_MS)
    # T/n: choosing engine speed control puts the dyno in torque control (it holds the load)
    page.select_option("select[name='engine-mode-1']", "speed")
    expect(page.locator("select[name='mode-1']")).to_have_value("torque")
    expect(page.locator("select[name='engine-mode-1']")).to_have_attribute("title", "mode pair T/n")
    # n/T needs its engine torque set-point
    page.select_option("select[name='engine-mode-2']", "torque")
    expect(page.locator("input[name='engine_torque_nm-2']")).to_have_class("cell-invalid")
    expect(page.locator("#seq-run-batch")).to_be_disabled()
    page.fill("input[name='engine_torque_nm-2']", "60")
    expect(page.locator("#seq-run-batch")).to_be_enabled()
    # dyno off with engine torque control is no pair of the bench
    page.select_option("select[name='mode-2']", "off")
    expect(page.locator("select[name='engine-mode-2']")).to_have_class("cell-invalid")
    expect(page.locator("#seq-msg")).to_contain_text("need fixing")
    page.select_option("select[name='mode-2']", "speed")
    page.select_option("#seq-controller", "fixed_pid")
    shot(page, screenshots, "sequence-editor-modes-1280")
    with page.expect_response(lambda r: r.url.endswith("/api/runs") and r.request.method == "POST") as created:
        page.click("#seq-run-batch")
    assert created.value.status == 201, created.value.text()
    doc = created.value.request.post_data_json
    assert doc["engine_control"] == {"speed_controller": "fixed_pid"}
    assert [s["engine_mode"] for s in doc["sequence"]][:3] == ["throttle", "speed", "torque"]
    assert doc["sequence"][2]["engine_torque_nm"] == 60 and "engine_torque_nm" not in doc["sequence"][1]
    run_id = created.value.json()["id"]
    httpx.post(f"{server}/api/runs/{run_id}/cancel")  # the design would identify three points: not needed here
    expect(page.locator("body")).to_contain_text(run_id[:8], timeout=TIMEOUT_MS)


#: Editor column -> (component schema, property) it is bounded by.
STEP_FIELDS = {
    "setpoint_rpm": ("SequenceStep", "setpoint_rpm"),
    "load_torque_nm": ("SequenceStep", "load_torque_nm"),
    "engine_torque_nm": ("SequenceStep", "engine_torque_nm"),
    "throttle_deg": ("SequenceStep", "throttle_deg"),
    "speed_rpm_per_s": ("RampRatesConfig", "speed_rpm_per_s"),
    "band_rpm": ("SettleConfig", "band_rpm"),
    "hold_s": ("SettleConfig", "hold_s"),
    "timeout_s": ("SettleConfig", "timeout_s"),
    "dwell_s": ("SequenceStep", "dwell_s"),
    "record_s": ("SequenceStep", "record_s"),
}


def _number(prop: dict[str, Any]) -> dict[str, Any]:
    return next((a for a in prop.get("anyOf", [prop]) if a.get("type") != "null"), prop)


def _cells(page) -> dict[str, tuple[float, float]]:  # type: ignore[no-untyped-def]
    rows = page.evaluate(
        "[...document.querySelectorAll('#seq-step-0 input[type=number]')].map(i => [i.name.slice(0, -2), i.min, i.max])"
    )
    return {name: (float(lo), float(hi)) for name, lo, hi in rows}


def test_the_editors_bounds_and_modes_are_the_published_step_schemas(page_and_errors, server):
    page = page_and_errors[0]
    defs = httpx.get(f"{server}/openapi.json").json()["components"]["schemas"]
    page.goto("/#/sequences")
    page.wait_for_function("window.sequenceView && window.sequenceView.previewPoints > 5", timeout=TIMEOUT_MS)
    cells = _cells(page)
    assert set(cells) == set(STEP_FIELDS)
    for name, (component, prop) in STEP_FIELDS.items():
        leaf = _number(defs[component]["properties"][prop])
        want = (leaf.get("minimum", leaf.get("exclusiveMinimum")), leaf.get("maximum", leaf.get("exclusiveMaximum")))
        assert cells[name] == want, (name, cells[name], want)
    step = defs["SequenceStep"]["properties"]
    for select, field in (("mode-0", "dyno_mode"), ("engine-mode-0", "engine_mode")):
        values = page.evaluate(f"[...document.querySelectorAll(\"select[name='{select}'] option\")].map(o => o.value)")
        assert values == step[field]["enum"], (select, values)
    # an exclusive minimum of the schema is refused at the bound itself
    page.fill("input[name='band_rpm-0']", "0")
    expect(page.locator("input[name='band_rpm-0']")).to_have_attribute("title", "must be above 0 and at most 1000 rpm")

    # a server publishing other bounds gets an editor with those bounds: nothing is typed into the page
    def narrowed(route: Route) -> None:
        spec = route.fetch().json()
        schemas = spec["components"]["schemas"]
        _number(schemas["SequenceStep"]["properties"]["setpoint_rpm"])["maximum"] = 6000
        schemas["SettleConfig"]["properties"]["hold_s"]["maximum"] = 20
        schemas["SequenceStep"]["properties"]["dwell_s"]["anyOf"] = [
            {"type": "number", "minimum": 0, "maximum": 3600},
            {"type": "null"},
        ]
        route.fulfill(json=spec)

    page.route("**/openapi.json", narrowed)
    page.reload()
    page.wait_for_function("window.sequenceView && window.sequenceView.previewPoints > 5", timeout=TIMEOUT_MS)
    assert _cells(page)["setpoint_rpm"][1] == 6000 and _cells(page)["hold_s"][1] == 20
    page.fill("input[name='setpoint_rpm-0']", "7000")
    expect(page.locator("input[name='setpoint_rpm-0']")).to_have_attribute("title", "must be between 0 and 6000 rpm")
    page.fill("input[name='setpoint_rpm-0']", "1500")
    page.fill("input[name='dwell_s-0']", "")  # nullable in this schema: an empty cell is allowed
    expect(page.locator("input[name='dwell_s-0']")).not_to_have_class("cell-invalid")
    page.fill("input[name='hold_s-0']", "30")
    expect(page.locator("input[name='hold_s-0']")).to_have_attribute("title", "must be between 0 and 20 s")
