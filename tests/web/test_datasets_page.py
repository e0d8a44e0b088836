"""Datasets page in Chromium: upload a CSV, map channels, set ranges, identify SS and TF, see the
order selection, the confidence bands and the empirical FRF, export the model; a bad file's
error appears next to the upload field."""

from __future__ import annotations

import io

import httpx
import numpy as np
import scipy.signal
from playwright.sync_api import expect

from tests.web.test_pages import TIMEOUT_MS, assert_plots_legible, shot


def _truth_csv(tmp_path) -> str:
    rng = np.random.default_rng(8)
    u = np.repeat(rng.uniform(-1, 1, 300), 8)
    y = scipy.signal.lfilter([0, 0, 0.01, 0.015, 0.005], np.poly([0.9, 0.7]), u) + 0.003 * rng.standard_normal(u.size)
    buf = io.StringIO()
    buf.write("time_s [s],throttle_deg [deg],engine_torque_nm [Nm]\n")
    np.savetxt(buf, np.column_stack([np.arange(u.size) * 0.01, u + 5, y + 40]), delimiter=",", fmt="%.10g")
    path = tmp_path / "bench-log.csv"
    path.write_text(buf.getvalue())
    return str(path)


#: Every axis title and tick label plotly draws, left, right and bottom.
AXIS_TEXT = ".xtitle, .ytitle, .y2title, .xtick text, .ytick text, .y2tick text"


def assert_axes_inside(page, plot_id: str) -> None:
    """Every axis title and tick label of ``plot_id`` lies inside the plot's div (0.5 px tolerance), the right axis included."""
    found = page.evaluate(
        """([id, sel]) => {
          const div = document.getElementById(id);
          const box = div.getBoundingClientRect();
          const texts = [...div.querySelectorAll(sel)].filter((e) => e.textContent.trim() && e.getBoundingClientRect().width > 0);
          const out = texts.filter((e) => {
            const r = e.getBoundingClientRect();
            return r.left < box.left - 0.5 || r.right > box.right + 0.5 || r.top < box.top - 0.5 || r.bottom > box.bottom + 0.5;
          });
          const desc = (e) => `${e.getAttribute("class") || e.parentNode.getAttribute("class")} '${e.textContent}'`;
          return { classes: texts.map((e) => e.getAttribute("class") || e.parentNode.getAttribute("class")), out: out.map(desc),
                   right: box.right, y2: texts.filter((e) => e.classList.contains("y2title")).map((e) => e.getBoundingClientRect().right) };
        }""",
        [plot_id, AXIS_TEXT],
    )
    assert "y2title" in found["classes"] and any(c.startswith("y2tick") for c in found["classes"]), found["classes"]
    assert not found["out"], (
        f"{plot_id}: clipped axis text {found['out']} (div right edge {found['right']}, y2 title {found['y2']})"
    )


def _upload_and_map(page, csv_path: str) -> None:
    page.set_input_files("#ds-file", csv_path)
    page.click("#ds-upload-btn")
    page.wait_for_function("window.datasetsView.selected", timeout=TIMEOUT_MS)
    page.select_option("#ds-input", "throttle_deg")
    page.select_option("#ds-output", "engine_torque_nm")
    page.fill("#ds-est_start", "0")
    page.fill("#ds-est_end", "16")
    page.fill("#ds-val_start", "16")
    page.fill("#ds-val_end", "23.9")


def _identify(page) -> None:
    page.click("#ds-identify")
    page.wait_for_function(
        "window.datasetsView.done === true || document.querySelector('#ds-run-error').textContent !== ''", timeout=90_000
    )
    expect(page.locator("#ds-run-error")).to_be_empty()


def test_right_hand_axes_are_not_clipped_at_1920(wide_page, screenshots, tmp_path):
    """Both charts with a right-hand axis (the channel preview, the SS order selection) keep it inside at 1920 x 1080."""
    page, _ = wide_page
    page.goto("/#/datasets")
    page.wait_for_function("window.datasetsView && window.datasetsView.loaded", timeout=TIMEOUT_MS)
    _upload_and_map(page, _truth_csv(tmp_path))
    page.wait_for_function("document.querySelector('#ds-preview-plot .y2title')", timeout=TIMEOUT_MS)
    assert_axes_inside(page, "ds-preview-plot")
    page.check("input[name='m-ss']")
    _identify(page)
    assert_axes_inside(page, "ds-order-plot")
    shot(page, screenshots, "datasets-identified-1920")


def test_upload_map_identify_and_export(page_and_errors, server, screenshots, tmp_path):
    page, errors = page_and_errors
    page.goto("/#/datasets")
    page.wait_for_function("window.datasetsView && window.datasetsView.loaded", timeout=TIMEOUT_MS)
    expect(page.locator("nav a.active")).to_have_text("Datasets")
    # a bad file: the message sits next to the upload field, nothing is stored
    bad = tmp_path / "log.xlsx"
    bad.write_bytes(b"PK")
    page.set_input_files("#ds-file", str(bad))
    page.click("#ds-upload-btn")
    expect(page.locator("#ds-upload-error")).to_contain_text("unknown file type '.xlsx'")
    gap = tmp_path / "gap.csv"
    gap.write_text("time_s,u,y\n" + "".join(f"{t:g},{t},{t}\n" for t in (0, 0.01, 0.02, 0.05, 0.06, 0.07)))
    page.set_input_files("#ds-file", str(gap))
    page.click("#ds-upload-btn")
    expect(page.locator("#ds-upload-error")).to_contain_text("time_s: 1 gap(s) in the time grid")
    shot(page, screenshots, "datasets-bad-file")
    # the two refusals were logged by the browser as failed requests: expected here, nothing else is
    assert len(errors) == 2 and all("status of 422" in e for e in errors), errors
    errors.clear()
    # the good file
    page.set_input_files("#ds-file", _truth_csv(tmp_path))
    page.click("#ds-upload-btn")
    page.wait_for_function("window.datasetsView.selected", timeout=TIMEOUT_MS)
    expect(page.locator("#ds-upload-error")).to_be_empty()
    page.select_option("#ds-input", "throttle_deg")
    page.select_option("#ds-output", "engine_torque_nm")
    page.fill("#ds-est_start", "0")
    page.fill("#ds-est_end", "16")
    page.fill("#ds-val_start", "16")
    page.fill("#ds-val_end", "23.9")
    page.wait_for_function("document.querySelector('#ds-preview-plot .y2title')", timeout=TIMEOUT_MS)
    assert_axes_inside(page, "ds-preview-plot")
    page.check("input[name='m-ss']")
    page.check("input[name='m-tf']")
    page.click("#ds-identify")
    page.wait_for_function(
        "window.datasetsView.done === true || document.querySelector('#ds-run-error').textContent !== ''", timeout=90_000
    )
    expect(page.locator("#ds-run-error")).to_be_empty()
    expect(page.locator(".ds-fit-table tbody tr")).to_have_count(2)
    # order selection, confidence bands, empirical FRF and coherence are drawn
    assert page.evaluate("document.querySelector('#ds-order-plot').data.length") == 3
    assert_axes_inside(page, "ds-order-plot")
    names = page.evaluate("document.querySelector('#ds-bode-plot').data.map(t => t.name)")
    assert "SS 95 % band" in names and "TF 95 % band" in names and "empirical FRF (H1) [dB]" in names
    assert page.evaluate("document.querySelector('#ds-bode-plot').layout.shapes.length") == 1  # excited band
    assert page.evaluate("document.querySelector('#ds-coherence-plot').data[0].y.length") > 10
    shot(page, screenshots, "datasets-identified")
    assert_plots_legible(page, "datasets-plots", screenshots)
    # export: every link of the SS row answers with a file
    hrefs = page.eval_on_selector_all(".ds-fit-table tbody tr:first-child a", "as => as.map(a => a.getAttribute('href'))")
    assert {h.rsplit(".", 1)[1] for h in hrefs} == {"json", "mat", "py"}
    for href in hrefs:
        r = httpx.get(server + href)
        assert r.status_code == 200 and "attachment" in r.headers["content-disposition"]
    assert "control.ss(" in httpx.get(server + hrefs[2]).text
