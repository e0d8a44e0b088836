"""Study pages end to end against the real server: identify, validate, cruise (with and without DOB), paper.

Each test fills the page's form, runs it, waits for the progress to finish and checks that our
numbers and plots are rendered (and, where the paper publishes figures, shown beside them).
"""

from __future__ import annotations

import math
import re
import time

from playwright.sync_api import expect

from tests.web.test_pages import assert_plots_legible

RUN_TIMEOUT_MS = 90_000
TIMEOUT_MS = 45_000  # a wait, not a timing: a loaded 2-core machine (load 25 in one CI run) needed more than 20 s to load a page
NUM = re.compile(r"^-?\d+(\.\d+)?$")


def shot(page, screenshots, name: str) -> None:
    page.evaluate("window.scrollTo(0, 0)")  # the sticky header would otherwise be drawn mid-page in a full-page shot
    page.screenshot(path=str(screenshots / f"{name}.png"), full_page=True)


def wait_results(page, timeout_ms: float = RUN_TIMEOUT_MS) -> str:
    page.wait_for_function(
        "window.kindView && window.kindView.status === 'succeeded' && window.studyView && window.studyView.rendered"
        " && window.studyView.id === window.kindView.runId",
        timeout=timeout_ms,
    )
    return page.evaluate("window.kindView.runId")


def n_traces(page, element_id: str) -> int:
    return page.evaluate(f"(document.getElementById({element_id!r}).data || []).length")


def fill(page, path: str, value: str) -> None:
    page.fill(f"[data-field='{path}'] input", value)


def test_identification_chirp_fit_on_model_board(page_and_errors, screenshots):
    page, errors = page_and_errors
    page.goto("/#/identify")
    page.wait_for_function(
        "window.kindView && window.kindView.page === 'identify' && window.kindView.previewPoints > 100", timeout=TIMEOUT_MS
    )
    # live validation: the sweep must stay below 0.4 x the decimation rate
    end_hz = page.locator("[data-field='excitation.end_hz']")
    end_hz.locator("input").fill("45")
    expect(end_hz.locator(".field-error")).to_contain_text("0.4")
    # the server's cross-field 422 names excitation.end_hz as its field: shown next to that field
    page.evaluate("window.EB_SKIP_CLIENT_VALIDATION = true")
    with page.expect_response(lambda r: r.url.endswith("/api/runs") and r.request.method == "POST") as resp:
        page.click("#kind-run")
    assert resp.value.status == 422
    assert resp.value.json()["error"]["field"] == "excitation.end_hz"
    expect(end_hz.locator(".field-error")).to_contain_text("40 Hz")
    page.evaluate("window.EB_SKIP_CLIENT_VALIDATION = false")
    errors[:] = [e for e in errors if "422" not in e]
    fill(page, "label", "ui identification chirp 0.2-8 Hz")
    fill(page, "excitation.start_hz", "0.2")
    fill(page, "excitation.end_hz", "8")
    fill(page, "excitation.duration_s", "8")
    expect(end_hz.locator(".field-error")).to_be_empty()
    page.wait_for_function("window.kindView.previewPoints > 100", timeout=TIMEOUT_MS)
    page.click("#kind-run")
    expect(page.locator("#kind-progress")).to_be_visible()
    run_id = wait_results(page)
    assert f"run={run_id}" in page.url
    board = page.locator("#model-board tbody tr")
    expect(board).to_have_count(4)
    for m in ("ss", "narx", "hw", "tf"):
        row = page.locator(f"#model-board tr[data-method='{m}']")
        for cls in ("fit-est", "fit-chirp", "fit-steps"):
            text = row.locator(f"td.{cls}").inner_text()
            assert NUM.match(text), (m, cls, text)
            assert 50.0 < float(text) <= 100.0, (m, cls, text)
    # the SS model's zeros are non-minimum phase (the paper's remark): flagged on the board and drawn in red
    expect(page.locator("#model-board tr[data-method='ss']")).to_contain_text("non-minimum phase")
    expect(page.locator("#nmp-notes")).to_contain_text("SS")
    assert page.evaluate("document.getElementById('pz-ss').data.some(t => /non-minimum-phase/.test(t.name) && t.x.length === 2)")
    assert page.evaluate("document.getElementById('pz-tf').data.every(t => t.name !== 'unit circle')")  # TF is the s-plane
    # plots have traces; fit % is in the legends
    assert n_traces(page, "board-overlay") == 5
    assert page.evaluate("document.getElementById('board-overlay').data.filter(t => / fit \\d/.test(t.name)).length") == 4
    assert n_traces(page, "plot-ident-recon") == 3
    assert n_traces(page, "plot-ident-est") == 5
    assert page.evaluate("document.getElementById('plot-ident-throttle').data[0].x.length") > 500
    assert n_traces(page, "plot-held-chirp") == 5 and n_traces(page, "plot-held-steps") == 5
    assert n_traces(page, "bode") == 6  # ss, hw, tf: magnitude + phase
    assert n_traces(page, "plot-resid-auto") == 4 + 2  # four models + the ±band
    shot(page, screenshots, "identify-results-1280")
    assert_plots_legible(page, "identify-plots", screenshots)
    # the run view (history deep link) renders the same panels
    page.evaluate("window.studyView = null")  # the kind page showed this run too: wait for the run view's own render
    page.goto(f"/#/runs/{run_id}")
    page.wait_for_function(
        f"window.studyView && window.studyView.id === {run_id!r} && window.studyView.rendered", timeout=TIMEOUT_MS
    )
    expect(page.locator("#model-board tbody tr")).to_have_count(4)
    assert n_traces(page, "plot-ident-est") == 5
    shot(page, screenshots, "run-view-identification")
    # "Validate these models" opens Validate with this run's SS / NARX / HW models picked
    page.click("#validate-these")
    page.wait_for_function(
        "window.kindView && window.kindView.page === 'validate' && window.kindView.storedModels >= 4", timeout=TIMEOUT_MS
    )
    expect(page.locator("[data-field='model_source'] select")).to_have_value("stored")
    picked = page.locator("[data-field='model_ids'] tbody input:checked")
    expect(picked).to_have_count(3)
    expect(page.locator("[data-field='model_ids'] .field-error")).to_be_empty()


def test_validation_rmse_table(page_and_errors, screenshots):
    page, errors = page_and_errors
    page.goto("/#/validate")
    page.wait_for_function("window.kindView && window.kindView.page === 'validate'", timeout=TIMEOUT_MS)
    fill(page, "label", "ui validation")
    page.uncheck("[data-field='methods'] input[value='narx']")
    page.uncheck("[data-field='sequences'] input[value='63_64_nm']")
    steps = page.locator("[data-field='user_steps']")
    steps.locator(".pair-add").click()
    steps.locator(".pair-add").click()
    cells = steps.locator("tbody input")
    cells.nth(0).fill("0")
    cells.nth(1).fill("60")
    cells.nth(2).fill("2")
    cells.nth(3).fill("250")
    # client check names the row and the range
    expect(steps.locator(".field-error")).to_contain_text("200")
    # the server's 422 (client checks bypassed) names user_steps.1.1: the cell is marked, the message is next to the table
    page.evaluate("window.EB_SKIP_CLIENT_VALIDATION = true")
    with page.expect_response(lambda r: r.url.endswith("/api/runs") and r.request.method == "POST") as resp:
        page.click("#kind-run")
    assert resp.value.status == 422
    assert resp.value.json()["error"]["field"] == "user_steps.1.1"
    expect(steps.locator(".field-error")).to_contain_text("row 2")
    expect(steps.locator("input.cell-invalid")).to_have_count(1)
    shot(page, screenshots, "validate-server-error")
    errors[:] = [e for e in errors if "422" not in e]
    page.evaluate("window.EB_SKIP_CLIENT_VALIDATION = false")
    cells.nth(3).fill("66")
    page.click("#kind-run")
    wait_results(page)
    expect(page.locator("#kind-run-info")).not_to_contain_text("null")  # no warning badge, and no stray text for it
    expect(page.locator("#kind-run-info .badge.st-warnings")).to_have_count(0)
    rows = page.locator("#rmse-table tbody tr")
    expect(rows).to_have_count(6)  # (full_range, 60_74_nm, user) x (ss, hw)
    for k in range(6):
        text = rows.nth(k).locator("td.ours").inner_text()
        assert NUM.match(text) and float(text) < 20.0, text
    # the paper's Table value is shown beside ours for the 60 -> 74 Nm step (SS: 0.5241 Nm), the same steps: a ratio
    row = page.locator("#rmse-table tr[data-seq='60_74_nm'][data-method='ss']")
    expect(row.locator("td.paper")).to_have_text("0.5241")
    expect(row.locator(".paper-test")).to_have_text("Table 6, the same steps")
    expect(row.locator(".ratio")).to_have_count(1)
    # Table 5 is the paper's own full-range sequence: shown for reference, no ratio, and the note says the same
    row = page.locator("#rmse-table tr[data-seq='full_range'][data-method='ss']")
    expect(row.locator("td.paper")).to_have_text("0.0144")
    expect(row.locator(".paper-test")).to_contain_text("Table 5, the paper's own (unpublished) sequence")
    expect(row.locator(".ratio")).to_have_count(0)
    expect(row).to_contain_text("different test")
    notes = page.locator("#validation-notes")
    expect(notes.locator("li")).to_have_count(2)
    expect(notes).to_contain_text("Table 5 is shown beside it for reference, with no ratio")
    expect(notes).to_contain_text("after the 3 s pre-roll")
    expect(notes).not_to_contain_text("Eq. 27")  # the cruise RMSE's note is not the validation's
    expect(page.locator("#rmse-table tr[data-seq='user'][data-method='hw']")).to_contain_text("not reported")
    expect(page.locator("#rmse-table tr[data-seq='user'][data-method='hw'] .paper-test")).to_have_text("not in the paper")
    assert n_traces(page, "plot-seq-60_74_nm") == 4 and n_traces(page, "plot-seq-user") == 4
    assert page.evaluate("document.getElementById('plot-seq-user').data[1].x.length") > 100
    assert_tiles_fit(page)
    shot(page, screenshots, "validate-results-1280")
    page.set_viewport_size({"width": 1920, "height": 1080})
    assert_tiles_fit(page)
    shot(page, screenshots, "validate-results-1920")
    assert_plots_legible(page, "validate-plots", screenshots)


#: JS: the study tiles whose value wraps (its box is taller than one line of its font), whose value and unit
#: overlap, or whose content is wider than the tile.
_BAD_TILES = """() => [...document.querySelectorAll(".study-tiles .tile")].flatMap(t => {
  const [k, v, u] = [".tile-k", ".tile-v", ".tile-u"].map(q => t.querySelector(q));
  const [bv, bu] = [v.getBoundingClientRect(), u.getBoundingClientRect()];
  const apart = !u.textContent || bv.right <= bu.left || bu.right <= bv.left || bv.bottom <= bu.top || bu.bottom <= bv.top;
  const oneLine = bv.height <= 1.5 * parseFloat(getComputedStyle(v).fontSize);
  return oneLine && apart && t.scrollWidth <= t.clientWidth ? [] :
    [`${k.textContent}: "${v.textContent}" ${bv.width.toFixed(0)}x${bv.height.toFixed(0)} px, "${u.textContent}" ${bu.width.toFixed(0)}x${bu.height.toFixed(0)} px, tile ${t.clientWidth} px`];
})"""


def assert_tiles_fit(page) -> None:
    """Every study tile shows its value on one line, clear of its unit, inside the tile."""
    assert page.locator(".study-tiles .tile").count()
    bad = page.evaluate(_BAD_TILES)
    assert not bad, bad


def _post_run(page, doc: dict) -> str:
    r = page.request.post("/api/runs", data=doc)
    assert r.ok, r.text()
    return r.json()["id"]


def _wait_run(page, run_id: str, timeout_s: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        run = page.request.get(f"/api/runs/{run_id}").json()
        if run["status"] not in ("queued", "running"):
            return run
        time.sleep(0.25)
    raise AssertionError(f"run {run_id} did not finish in {timeout_s} s")


def test_validate_stored_models(page_and_errors, screenshots):
    page, errors = page_and_errors
    # two short identifications in parallel (the server has 2 workers): SS + HW at 5 deg, SS at 8 deg
    at5 = _post_run(
        page,
        {
            "kind": "identification",
            "label": "ui stored ss+hw 5 deg",
            "throttle_deg": 5,
            "methods": ["ss", "hw"],
            "excitation": {"duration_s": 8},
        },
    )
    at8 = _post_run(
        page,
        {
            "kind": "identification",
            "label": "ui stored ss 8 deg",
            "throttle_deg": 8,
            "methods": ["ss"],
            "excitation": {"duration_s": 8},
        },
    )
    assert _wait_run(page, at5)["status"] == "succeeded"
    assert _wait_run(page, at8)["status"] == "succeeded"
    models5 = {m["name"].split(" @ ")[0]: m for m in page.request.get(f"/api/models?run_id={at5}").json()["items"]}
    models8 = page.request.get(f"/api/models?run_id={at8}").json()["items"]
    ss5, hw5, ss8 = models5["ss"]["id"], models5["hw"]["id"], models8[0]["id"]

    page.goto("/#/validate")
    page.wait_for_function(
        "window.kindView && window.kindView.page === 'validate' && window.kindView.storedModels >= 3", timeout=TIMEOUT_MS
    )
    picker = page.locator("[data-field='model_ids']")
    expect(picker).to_be_hidden()
    page.select_option("[data-field='model_source'] select", "stored")
    expect(picker).to_be_visible()
    expect(page.locator("[data-field='throttle_deg']")).to_be_hidden()
    expect(page.locator("[data-field='methods']")).to_be_hidden()
    # every stored model, newest first
    listed = page.request.get("/api/models?limit=100").json()["items"]
    shown = picker.locator("tbody tr").evaluate_all("rows => rows.map(r => r.dataset.value)")
    assert shown == [m["id"] for m in listed], (shown, listed)
    stamps = [m["created_at"] for m in listed]
    assert stamps == sorted(stamps, reverse=True), stamps
    expect(picker.locator(f"tr[data-value='{ss5}'] a")).to_have_attribute("href", f"#/runs/{at5}")
    box = lambda mid: picker.locator(f"tr[data-value='{mid}'] input[type=checkbox]")  # noqa: E731
    err = picker.locator(".field-error")
    # two SS models: one per type
    box(ss5).check()
    box(ss8).check()
    expect(err).to_contain_text("one model per type")
    # models of two operating points
    box(ss5).uncheck()
    box(hw5).check()
    expect(err).to_contain_text("different operating points")
    shot(page, screenshots, "validate-stored-picker-error")
    # the server checks it too, before anything runs: its 422 is placed next to the picker
    page.evaluate("window.EB_SKIP_CLIENT_VALIDATION = true")
    with page.expect_response(lambda r: r.url.endswith("/api/runs") and r.request.method == "POST") as resp:
        page.click("#kind-run")
    assert resp.value.status == 422 and resp.value.json()["error"]["field"] == "model_ids"
    expect(err).to_contain_text("different operating points")
    errors[:] = [e for e in errors if "422" not in e]
    page.evaluate("window.EB_SKIP_CLIENT_VALIDATION = false")
    box(ss8).uncheck()
    box(ss5).check()
    expect(err).to_be_empty()
    page.uncheck("[data-field='sequences'] input[value='full_range']")
    page.uncheck("[data-field='sequences'] input[value='63_64_nm']")
    fill(page, "label", "ui validation of stored models")

    # an unknown id (e.g. a model listed before it vanished): the server's 422 names model_ids.<k>, shown next to the picker
    page.evaluate("""() => {
      const body = document.querySelector("[data-field='model_ids'] tbody");
      const tr = body.querySelector("tr").cloneNode(true);
      tr.dataset.value = "no-such-model";
      const cb = tr.querySelector("input"); cb.value = "no-such-model"; cb.checked = true;
      tr.querySelector("td:nth-child(2)").textContent = "ghost model";
      body.append(tr);
    }""")
    with page.expect_response(lambda r: r.url.endswith("/api/runs") and r.request.method == "POST") as resp:
        page.click("#kind-run")
    assert resp.value.status == 422
    assert resp.value.json()["error"]["field"] == "model_ids.2"
    expect(err).to_contain_text("no stored model with id 'no-such-model'", ignore_case=True)
    expect(err).to_contain_text("ghost model")
    expect(picker.locator("tr.row-invalid")).to_have_count(1)
    shot(page, screenshots, "validate-stored-unknown-id")
    errors[:] = [e for e in errors if "422" not in e]
    page.evaluate("document.querySelector(\"[data-field='model_ids'] tr[data-value='no-such-model']\").remove()")

    with page.expect_request(lambda r: r.url.endswith("/api/runs") and r.method == "POST") as req:
        page.click("#kind-run")
    sent = req.value.post_data_json
    assert sorted(sent["model_ids"]) == sorted([ss5, hw5]) and "methods" not in sent and "model_source" not in sent
    wait_results(page)
    expect(page.locator("#rmse-table tbody tr")).to_have_count(2)
    for m in ("ss", "hw"):
        text = page.locator(f"#rmse-table tr[data-seq='60_74_nm'][data-method='{m}'] td.ours").inner_text()
        assert NUM.match(text) and float(text) < 20.0, (m, text)
    note = page.locator("#stored-models-note")
    expect(note).to_contain_text("Stored models validated (2)")
    expect(note).to_contain_text(models5["hw"]["name"])
    expect(note.locator(f"li[data-model='{ss5}'] a")).to_have_attribute("href", f"#/runs/{at5}")
    expect(page.locator("#validation-board")).to_have_count(0)
    expect(page.locator(".study-tiles").first).to_contain_text("Operating throttle")
    assert n_traces(page, "plot-seq-60_74_nm") == 4
    shot(page, screenshots, "validate-stored-results-1280")


def sig3(value: float) -> str:
    """``value`` to 3 significant digits in fixed notation (the web's fmtSig for magnitudes >= 1e-4)."""
    decimals = 2 - math.floor(math.log10(abs(value)))
    return f"{value:.{max(decimals, 0)}f}"


def _check_design_warnings(page, run_id: str, screenshots) -> None:
    """A cruise design above its stated bound: the run succeeded, and says so first wherever it is shown.

    Oracle: the run's own combined-loop checks (flagged = above the bound or unstable), read over REST.
    """
    run = page.request.get(f"/api/runs/{run_id}").json()
    s = run["summary"]
    flagged_kinds = [k for k in s["metrics"] if any(c["flagged"] for c in s["design"]["checks"].get(k, []))]
    assert flagged_kinds, "the default design exceeds its bounds between the points"
    assert run["status"] == "succeeded" and run["has_warnings"] is True
    assert len(s["warnings"]) == len(flagged_kinds) and run["reason"].startswith(
        f"succeeded with warnings ({len(flagged_kinds)}):"
    )
    listed = next(r for r in page.request.get("/api/runs?kind=cruise&limit=50").json()["items"] if r["id"] == run_id)
    assert listed["has_warnings"] is True
    # the kind page: a badge beside the status and the headline above the tables
    expect(page.locator("#kind-run-info .badge.st-warnings")).to_be_visible()
    head = page.locator("#cruise-warnings")
    expect(head).to_be_visible()
    expect(head).to_contain_text(f"Succeeded with {len(flagged_kinds)} design warning")
    expect(head.locator("li")).to_have_count(len(flagged_kinds))
    box = head.bounding_box()
    tables = page.locator("#cruise-tables").bounding_box()
    assert box is not None and tables is not None and box["y"] < tables["y"]  # first, above the metrics
    # the peak throttle rate to 3 significant digits (not rounded to 1 deg/s)
    for c, m in s["metrics"].items():
        cell = page.locator(f"#metrics-table tr[data-controller='{c}'] td.throttle-rate").inner_text()
        assert cell == sig3(m["max_throttle_rate_deg_per_s"]), (c, cell, m["max_throttle_rate_deg_per_s"])
    shot(page, screenshots, "cruise-warnings-1280")
    # the history list: a warning badge beside "succeeded", the reason as its tooltip
    page.goto("/#/history?kind=cruise")
    page.wait_for_function("window.historyView && window.historyView.loaded", timeout=TIMEOUT_MS)
    badge = page.locator(f"#history-rows tr[data-id='{run_id}'] .badge.st-warnings")
    expect(badge).to_be_visible()
    expect(badge).to_have_attribute("title", run["reason"])
    shot(page, screenshots, "history-warnings-1280")
    # the run view: the badge in the header, the reason as the status line in the warning style, the headline
    page.evaluate("window.studyView = null")
    page.goto(f"/#/runs/{run_id}")
    page.wait_for_function(
        f"window.studyView && window.studyView.id === {run_id!r} && window.studyView.rendered", timeout=TIMEOUT_MS
    )
    expect(page.locator("#run-status .badge.st-warnings")).to_be_visible()
    expect(page.locator("#run-reason")).to_have_class("reason warn")
    expect(page.locator("#run-reason")).to_have_text(run["reason"])
    expect(page.locator("#cruise-warnings li")).to_have_count(len(flagged_kinds))
    shot(page, screenshots, "run-view-warnings-1280")
    page.set_viewport_size({"width": 1920, "height": 1080})
    shot(page, screenshots, "run-view-warnings-1920")
    page.goto("/#/history?kind=cruise")
    page.wait_for_function("window.historyView && window.historyView.loaded", timeout=TIMEOUT_MS)
    shot(page, screenshots, "history-warnings-1920")
    page.set_viewport_size({"width": 1280, "height": 800})
    # back to the kind page with this run, for the rest of the test
    page.evaluate("window.studyView = null")
    page.goto(f"/#/cruise?run={run_id}")
    wait_results(page)


def test_cruise_with_and_without_dob(page_and_errors, screenshots):
    page, _ = page_and_errors
    page.goto("/#/cruise")
    page.wait_for_function(
        "window.kindView && window.kindView.page === 'cruise' && window.kindView.previewPoints > 100", timeout=TIMEOUT_MS
    )
    fill(page, "label", "ui cruise GS vs GS+DOB")
    page.uncheck("[data-field='controllers'] input[value='fixed_pid']")
    expect(page.locator("[data-field='controllers'] input[value='gain_scheduled']")).to_be_checked()
    expect(page.locator("[data-field='controllers'] input[value='gain_scheduled_dob']")).to_be_checked()
    # the load picker: a table profile shows the editable table and redraws the preview
    page.select_option("[data-field='load.type'] select", "table")
    expect(page.locator("[data-field='load.points'] tbody tr")).to_have_count(5)
    page.select_option("[data-field='load.type'] select", "paper_up")
    expect(page.locator("[data-field='load.points']")).to_be_hidden()
    page.click("#kind-run")
    run_id = wait_results(page)
    rows = page.locator("#metrics-table tbody tr")
    expect(rows).to_have_count(2)
    _check_design_warnings(page, run_id, screenshots)
    gs = page.locator("#metrics-table tr[data-controller='gain_scheduled'] td.max-dev").inner_text()
    dob = page.locator("#metrics-table tr[data-controller='gain_scheduled_dob'] td.max-dev").inner_text()
    assert NUM.match(gs) and NUM.match(dob), (gs, dob)
    assert float(dob) < float(gs), (gs, dob)
    # paper ramp up: the paper's Table 8 values are beside ours
    expect(page.locator("#metrics-table tr[data-controller='gain_scheduled_dob'] td.paper").first).to_have_text("28")
    # every controller's Ms beside its metrics, the ratio ours / paper, and the one-sentence explanations
    assert NUM.match(page.locator("#metrics-table tr[data-controller='gain_scheduled_dob'] td.ms").inner_text())
    ratio = page.locator("#metrics-table tr[data-controller='gain_scheduled_dob'] td.ratio").first.inner_text()
    assert ratio.endswith("×") and float(ratio[:-1]) == round(float(dob) / 28.0, 2), ratio
    expect(page.locator("#cruise-notes li[data-note='cruise']")).to_contain_text("effective damping")
    expect(page.locator("#design-table tbody tr")).to_have_count(4)  # 3 scheduling points + fixed PID
    assert NUM.match(page.locator("#design-table tr[data-point='5'] td.damping").inner_text())
    expect(page.locator("#cruise-flagged")).to_be_visible()
    assert page.evaluate("document.getElementById('plot-cruise-speed_rpm').data.filter(t => /PID/.test(t.name)).length") == 2
    assert n_traces(page, "plot-cruise-throttle_command_deg") == 2
    assert n_traces(page, "plot-cruise-load_torque_nm") == 2
    # the loop Bode: per scheduling point one PID trace (solid) and one PID + DOB trace (dotted), magnitude and phase
    n_points = 3
    mag = page.evaluate(
        "document.getElementById('cruise-loop-bode').data.filter(t => (t.yaxis || 'y') === 'y').map(t => t.line.dash)"
    )
    phase = page.evaluate("document.getElementById('cruise-loop-bode').data.filter(t => t.yaxis === 'y2').length")
    assert len(mag) == 2 * n_points and phase == 2 * n_points, (mag, phase)
    assert mag.count("solid") == n_points and mag.count("dot") == n_points, mag
    assert page.evaluate("document.getElementById('cruise-loop-bode').layout.xaxis2.type") == "log"
    assert page.evaluate("document.getElementById('cruise-loop-bode').layout.shapes.some(s => s.y0 === 0 && s.yref === 'y')")
    page.locator("#cruise-loop-bode").scroll_into_view_if_needed()
    page.locator("#cruise-loop-bode").screenshot(path=str(screenshots / "cruise-loop-bode.png"))
    shot(page, screenshots, "cruise-results-1280")
    assert_plots_legible(page, "cruise-plots", screenshots)

    # the tuner: moving the Ms target retunes on the identified model and redraws responses and margins
    page.wait_for_function("window.studyView.tuned >= 1", timeout=TIMEOUT_MS)
    ms0 = page.locator("#tuner-tiles .tile:nth-child(4) .tile-v").inner_text()
    assert abs(float(ms0) - 1.5) < 0.01, ms0
    page.select_option("#tuner-point", "5")
    page.wait_for_function("window.studyView.tuned >= 2", timeout=TIMEOUT_MS)
    page.locator("#tuner-ms").fill("2")
    page.wait_for_function("window.studyView.tuned >= 3", timeout=TIMEOUT_MS)
    assert abs(float(page.locator("#tuner-tiles .tile:nth-child(4) .tile-v").inner_text()) - 2.0) < 0.01
    for box in ("tuner-reference", "tuner-load", "tuner-bode"):
        assert n_traces(page, box) >= 2
    page.click("#tuner-save")
    expect(page.locator("#tuner-status")).to_contain_text("Saved the 5 deg gains")
    page.locator("#tuner-bode").scroll_into_view_if_needed()
    shot(page, screenshots, "cruise-tuner")
    # the next cruise run from the form carries the saved gains of the 5 deg point
    page.goto("/#/cruise")
    page.wait_for_function("window.kindView && window.kindView.page === 'cruise'", timeout=TIMEOUT_MS)
    page.select_option("[data-field='gains_source'] select", "saved")
    with page.expect_request(lambda r: r.url.endswith("/api/runs") and r.method == "POST") as req:
        page.click("#kind-run")
    body = req.value.post_data_json
    assert [g["throttle_deg"] for g in body["gains"]] == [5] and body["gains"][0]["kp_deg_per_rpm"] > 0
    page.wait_for_function("window.kindView && window.kindView.runId", timeout=TIMEOUT_MS)
    page.evaluate("fetch(`/api/runs/${window.kindView.runId}/cancel`, {method: 'POST'})")


def test_paper_run_tables_beside_paper(wide_page, screenshots):
    page, _ = wide_page
    page.goto("/#/paper")
    page.wait_for_function("window.kindView && window.kindView.page === 'paper'", timeout=TIMEOUT_MS)
    page.click("#kind-run")
    expect(page.locator("#kind-progress")).to_be_visible()
    wait_results(page, 3 * RUN_TIMEOUT_MS)  # the paper run holds the robustness study's 33 runs too
    expect(page.locator("#paper-ident-table tbody tr")).to_have_count(4)
    expect(page.locator("#paper-ident-table tr[data-method='ss'] td.paper")).to_have_text("91.57")
    assert NUM.match(page.locator("#paper-ident-table tr[data-method='ss'] td.ours").inner_text())
    expect(page.locator("#paper-rmse-table tbody tr")).to_have_count(9)
    # Table 5 is the paper's own full-range sequence: shown, no ratio; Tables 6-7 are ours: a ratio
    expect(page.locator("#paper-rmse-table tr[data-seq='full_range'][data-method='ss'] .ratio")).to_have_count(0)
    expect(page.locator("#paper-rmse-table tr[data-seq='full_range'][data-method='ss']")).to_contain_text("different test")
    expect(page.locator("#paper-rmse-table tr[data-seq='63_64_nm'][data-method='ss'] .ratio")).to_have_count(1)
    # the paper design exceeds its bounds between the points (as the cruise one): the headline says so first
    run = page.request.get(f"/api/runs/{page.evaluate('window.kindView.runId')}").json()
    assert run["has_warnings"] and run["summary"]["warnings"]
    expect(page.locator("#paper-warnings li")).to_have_count(len(run["summary"]["warnings"]))
    expect(page.locator("#paper-cruise-ours tbody tr")).to_have_count(10)  # 5 controllers, the fairness row included, x 2 ramps
    expect(
        page.locator("#paper-cruise-ours tr[data-ramp='ramp_up'][data-controller='gain_scheduled_matched_ms']")
    ).to_contain_text("GS PID at the DOB's Ms")
    assert (
        page.locator("#paper-cruise-ours tr[data-ramp='ramp_up'][data-controller='gain_scheduled'] td.ratio")
        .first.inner_text()
        .endswith("×")
    )
    assert page.locator("#paper-ident-table tr[data-method='ss'] td.ratio").inner_text().endswith("×")
    expect(page.locator("#paper-robustness tbody tr")).to_have_count(11)
    expect(page.locator("#paper-cruise-notes li")).to_have_count(2)
    expect(page.locator("#paper-validation-notes li")).to_have_count(2)
    expect(
        page.locator("#paper-cruise-ours tr[data-ramp='ramp_down'][data-controller='gain_scheduled'] td.paper").first
    ).to_have_text("62")
    assert page.evaluate("document.getElementById('plot-ramp_up-speed_rpm').data.filter(t => /PID/.test(t.name)).length") == 5
    assert n_traces(page, "plot-ramp_down-throttle_command_deg") == 5
    expect(page.locator(".study-tiles").first).to_contain_text("Elapsed")
    n_points = page.locator("#design-table tbody tr:not(.row-fixed)").count()
    assert n_points >= 1
    assert n_traces(page, "paper-loop-bode") == 4 * n_points  # (PID, PID + DOB) x (magnitude, phase)
    page.locator("#paper-loop-bode").screenshot(path=str(screenshots / "paper-loop-bode.png"))
    shot(page, screenshots, "paper-results-1920")
    assert_plots_legible(page, "paper-plots", screenshots)


def test_cruise_schedules_on_stored_models(page_and_errors, screenshots):
    page, _ = page_and_errors
    first = _post_run(
        page,
        {
            "kind": "cruise",
            "label": "ui cruise model source",
            "duration_s": 4,
            "controllers": ["gain_scheduled"],
            "schedule_throttle_deg": [3, 5],
        },
    )
    assert _wait_run(page, first, timeout_s=120)["status"] == "succeeded"
    items = page.request.get(f"/api/models?run_id={first}").json()["items"]
    ids = {m["name"].split(" deg")[0].replace(" @ ", ""): m["id"] for m in items}  # "ss3", "tf3", "ss5", "tf5"
    assert sorted(ids) == ["ss3", "ss5", "tf3", "tf5"], ids
    page.goto("/#/cruise")
    page.wait_for_function(
        "window.kindView && window.kindView.page === 'cruise' && window.kindView.storedModels >= 4", timeout=TIMEOUT_MS
    )
    fill(page, "label", "ui cruise on stored 3 deg models")
    fill(page, "schedule_throttle_deg", "3, 5")
    fill(page, "duration_s", "4")
    for c in ("fixed_pid", "gain_scheduled_dob"):
        page.uncheck(f"[data-field='controllers'] input[value='{c}']")
    picker = page.locator("[data-field='model_ids']")
    expect(picker).to_be_hidden()
    page.select_option("[data-field='model_source'] select", "stored")
    expect(picker).to_be_visible()
    box = lambda mid: picker.locator(f"tr[data-value='{mid}'] input[type=checkbox]")  # noqa: E731
    box(ids["ss3"]).check()
    expect(picker.locator(".field-error")).to_contain_text("needs an SS and a TF model")
    box(ids["tf3"]).check()
    expect(picker.locator(".field-error")).to_have_text("")
    page.click("#kind-run")
    wait_results(page)
    # 3 deg is scheduled on the stored models, 5 deg was identified by this run
    expect(page.locator("#design-table tr[data-point='3'][data-source='stored']")).to_have_count(1)
    expect(page.locator("#design-table tr[data-point='5'][data-source='identified']")).to_have_count(1)
    expect(page.locator("#design-table tr[data-point='3'] td").first).to_contain_text("stored models")
    shot(page, screenshots, "cruise-stored-models")
