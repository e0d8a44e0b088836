"""The Sweep page in headless Chromium: build a grid sweep from a stored run, watch it, read the plots.

Oracle: what the page shows equals the member table the API returns (statuses, count); the heat
map cell count equals the grid's size; a member with its own run opens that run's view.
"""

from __future__ import annotations

import httpx
from playwright.sync_api import expect

TIMEOUT_MS = 60_000


def test_grid_sweep_from_a_stored_run(page_and_errors, screenshots, server):  # type: ignore[no-untyped-def]
    page, errors = page_and_errors
    base = httpx.post(
        f"{server}/api/runs",
        json={"kind": "bench", "duration_s": 2.0, "label": "sweep base", "throttle": {"type": "constant", "value_deg": 5.0}},
        timeout=10,
    ).json()["id"]
    page.goto(f"/#/sweep?from={base}")
    expect(page.locator("#sweep-base")).to_have_value(base)
    page.locator(".sw-values").first.fill("0.1, 0.15, 0.2")
    page.click("text=add field")
    page.locator(".sw-path").nth(1).fill("throttle.value_deg")
    page.locator(".sw-values").nth(1).fill("3, 5, 8")
    page.check("#sweep-keep")
    page.fill("#sweep-label", "ui inertia x throttle")
    page.screenshot(path=str(screenshots / "sweep-builder.png"), full_page=True)
    page.click("#sweep-start")
    page.wait_for_url("**/#/sweep/*", timeout=TIMEOUT_MS)
    sweep_id = page.url.rsplit("/", 1)[1]
    expect(page.locator(".sweep-head .badge")).to_have_text("succeeded", timeout=TIMEOUT_MS)
    page.select_option("#sweep-metric", "mean_engine_torque_last_1s_nm")
    expect(page.locator(".members tbody tr")).to_have_count(9)
    members = httpx.get(f"{server}/api/runs/{sweep_id}/members", timeout=10).json()["items"]
    assert [m["status"] for m in members] == ["succeeded"] * 9
    page.wait_for_function(
        "document.querySelector('.sweep-main.js-plotly-plot')?.data?.[0]?.type === 'heatmap'", timeout=TIMEOUT_MS
    )
    z = page.evaluate("document.querySelector('.sweep-main.js-plotly-plot').data[0].z")
    assert len(z) == 3 and all(len(row) == 3 and all(v is not None for v in row) for row in z)
    # more throttle: more engine torque at every inertia (the rows of the heat map are throttle values)
    assert all(z[2][i] > z[0][i] for i in range(3))
    title = page.evaluate("document.querySelector('.sweep-main.js-plotly-plot').layout.title.text")
    assert "mean_engine_torque_last_1s_nm" in title
    page.screenshot(path=str(screenshots / "sweep-results.png"), full_page=True)
    page.click(".members tbody tr >> nth=4 >> a")
    page.wait_for_url(f"**/#/runs/{members[4]['run_id']}", timeout=TIMEOUT_MS)
    errors.check()
