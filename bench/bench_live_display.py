"""Live display: time to redraw the console's strip charts with a 10 min window, decimated vs every sample.

A real server (uvicorn subprocess) and headless Chromium: a live session runs its whole 600 s
(the server's cap) at 100x real time with the 10 min window chosen, so the page's sample store
holds 10 min of stream frames (decimated by the server from the 1 kHz simulation to
``--stream-hz``).  Then the six default charts are redrawn ``--repeats`` times through the
page's own redraw (min/max decimation to at most 1600 points per trace), and, as the peer,
the same two speed traces are drawn by plotly with every sample (what a chart that keeps
all points does).  Prints median and worst redraw times and the points drawn, and how late a 50 ms timer fires in the page while the charts follow the stream
(the console's responsiveness).

    python bench/bench_live_display.py                  # 100 Hz stream (the default setting)
    python bench/bench_live_display.py --stream-hz 1000 # every simulated sample streamed
"""

from __future__ import annotations

import argparse
import statistics
import tempfile

from playwright.sync_api import sync_playwright

from server.testing import start_server, stop_server

CHROMIUM = "/usr/bin/chromium"

LAG_JS = """() => {
  window.__lag = [];
  let last = performance.now();
  setInterval(() => {
    const now = performance.now();
    window.__lag.push([window.stats.lastT || 0, now - last - 50]);
    last = now;
  }, 50);
}"""

PEER_JS = """() => {
  const b = window.stats.buffer, box = document.createElement("div");
  box.style.cssText = "width: 600px; height: 300px; position: absolute; left: -9999px";
  document.body.append(box);
  const names = ["speed_rpm", "speed_setpoint_rpm"];
  const times = [], decimate = [];
  let n = 0;
  for (let k = 0; k < REPEATS; k++) {
    const t0 = performance.now();
    const w = b.window(names, 0, 1e9, Infinity); // fresh arrays, as new samples would give
    n = w.n;
    Plotly.react(box, w.ys.map((y, i) => ({ type: "scatter", mode: "lines", x: w.x, y, name: names[i] })), { xaxis: { range: [0, 600 + k] } });
    times.push(performance.now() - t0);
    const t1 = performance.now();
    b.window(names, 0, 1e9, 1600);
    decimate.push(performance.now() - t1);
  }
  Plotly.purge(box); box.remove();
  return { times, n, decimate };
}"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stream-hz", type=float, default=100.0)
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        proc, base = start_server(
            tmp, env={"ENGINEBENCH_STREAM_SAMPLE_RATE_HZ": str(args.stream_hz), "ENGINEBENCH_MAX_WORKERS": "1"}
        )
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=["--no-sandbox", "--disable-gpu"])
                page = browser.new_context(viewport={"width": 1920, "height": 1080}, base_url=base, bypass_csp=True).new_page()
                page.goto("/#/bench")
                page.wait_for_function("window.stats && window.stats.chartsReady", timeout=30_000)
                page.select_option("#window-select", "600")
                page.fill("input[name='realtime_factor']", "100")
                # event-loop lag probe: how late a 50 ms timer fires while the charts follow the stream
                page.evaluate(LAG_JS)
                page.click("#live-start")
                page.wait_for_function("window.stats.status === 'succeeded'", timeout=120_000)
                lag = page.evaluate("window.__lag.filter(([t]) => t > 300).map(([, ms]) => ms)")  # once > 5 min is shown
                samples = page.evaluate("window.stats.buffer.length")
                ours = [page.evaluate("window.stats.timeRedraw()") for _ in range(args.repeats)]
                drawn = page.evaluate("window.stats.chartView().map((v) => v.drawn)")
                peer = page.evaluate(PEER_JS.replace("REPEATS", str(args.repeats)))
                browser.close()
        finally:
            stop_server(proc)
    print(f"stream {args.stream_hz:g} Hz, 10 min window: {samples} samples per channel in the page's store")
    print(f"console redraw, 6 charts (decimated, points per trace {drawn}):")
    print(f"  median {statistics.median(ours):8.1f} ms   worst {max(ours):8.1f} ms")
    print(f"peer: plotly with every sample, 1 chart of 2 traces x {peer['n']} points:")
    print(f"  median {statistics.median(peer['times']):8.1f} ms   worst {max(peer['times']):8.1f} ms")
    q = statistics.quantiles(lag, n=20)
    print(
        f"while streaming with 5-10 min shown: 50 ms timer late by median {statistics.median(lag):.0f} ms, "
        f"95th percentile {q[-1]:.0f} ms, worst {max(lag):.0f} ms ({len(lag)} ticks)"
    )
    print(f"min/max decimation alone of 2 traces to 1600 points: median {statistics.median(peer['decimate']):.2f} ms")
    per_chart_ours = statistics.median(ours) / len(drawn)
    print(
        f"per chart: {per_chart_ours:.1f} ms decimated vs {statistics.median(peer['times']):.1f} ms every sample "
        f"(ratio {statistics.median(peer['times']) / per_chart_ours:.1f}x)"
    )


if __name__ == "__main__":
    main()
