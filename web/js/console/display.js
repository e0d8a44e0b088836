// The live display: readout tiles and strip charts of any streamed channel, their channel pickers,
// the time window and the linked x-zoom, laid out per browser (livelayout.js). It keeps the samples
// (a LiveBuffer) and redraws on a paced loop; the store feeds it frames and the safe state.
import { el, fmt } from "../ui.js";
import { loadPlotly, units } from "../charts.js";
import { LiveBuffer } from "../livebuffer.js";
import { LiveChart } from "../livechart.js";
import {
  loadLayout,
  saveLayout,
  clearLayout,
  channelSelect,
  channelChecks,
  windowSelect,
  MAX_TILES,
  MAX_CHARTS,
} from "../livelayout.js";

/** Chart redraw tick [ms] and the longest a tick may draw for [ms] (more charts wait for the next tick). */
const FLUSH_MS = 100,
  FRAME_BUDGET_MS = 40;
/** Decimals a readout tile shows, by unit. */
const DECIMALS = { rpm: 0, Nm: 1, deg: 2, A: 1, V: 1, kPa: 1 };

const smallBtn = (id, title, text, extra = {}) => el("button", { class: "btn small", id, title, text, ...extra });

function tileNode(view, name, i) {
  const L = view.layout;
  const v = el("span", { class: "tile-v", id: `ro-${i}`, text: "—" });
  const pick = channelSelect({
    id: `tile-pick-${i}`,
    names: view.names,
    value: name,
    unitOf: view.unitOf,
    ariaLabel: `Tile ${i + 1} channel`,
    onChange: (n) => {
      L.tiles[i] = n;
      view.changed();
      buildTiles(view);
    },
  });
  const drop = el("button", {
    class: "tile-x",
    title: "Remove this tile",
    "aria-label": `Remove tile ${i + 1}`,
    text: "×",
    disabled: L.tiles.length === 1,
  });
  drop.addEventListener("click", () => {
    L.tiles.splice(i, 1);
    view.changed();
    buildTiles(view);
  });
  // a select cannot wrap its text: the label shows the channel's full name (wrapping) and the
  // transparent picker lies over it, so a click on the label opens the picker
  const full = pick.selectedIndex >= 0 ? pick.options[pick.selectedIndex].text : name;
  pick.title = full;
  const head = el(
    "div",
    { class: "tile-head", title: full },
    el("span", { class: "tile-k", id: `tile-label-${i}`, text: full.replace(/ \[[^\]]*\]$/, "") }),
    pick,
  );
  const node = el(
    "div",
    { class: "tile", id: `tile-${i}`, title: full },
    head,
    drop,
    v,
    el("span", { class: "tile-u", text: view.unitOf(name) }),
  );
  return { name, v, node };
}

function buildTiles(view) {
  view.tiles = view.layout.tiles.map((name, i) => tileNode(view, name, i));
  view.readouts.replaceChildren(...view.tiles.map((t) => t.node));
  view.addTileBtn.disabled = view.layout.tiles.length >= MAX_TILES;
  paintTiles(view);
}

function paintTiles(view) {
  for (const t of view.tiles) {
    const v = view.buffer.last(t.name);
    t.v.textContent = v === null ? "—" : fmt(Math.abs(v) < 1e-6 ? 0 : v, DECIMALS[view.unitOf(t.name)] ?? 2);
  }
}

function chartCell(view, spec, i) {
  const L = view.layout;
  const box = el("div", { class: "chart", id: `chart-${i}` });
  const lock = el("input", { type: "checkbox", id: `ylock-${i}`, checked: Boolean(spec.yLock) });
  const drop = smallBtn(`chart-remove-${i}`, "Remove this chart", "×", { disabled: L.charts.length === 1 });
  const chart = new LiveChart(box, {
    channels: spec.channels,
    yLock: spec.yLock,
    unitOf: view.unitOf,
    placeholder: "No data — start a session (S)",
    onXZoom: (r) => setZoom(view, r),
    onYLock: (r) => {
      spec.yLock = r;
      lock.checked = Boolean(r);
      view.changed();
    },
  });
  lock.addEventListener("change", () => {
    chart.setLock(lock.checked);
    chart.render(view.buffer, L.windowS);
  });
  drop.addEventListener("click", () => {
    L.charts.splice(i, 1);
    view.changed();
    buildCharts(view);
  });
  const picker = channelChecks({
    id: `chart-pick-${i}`,
    names: view.names,
    chosen: spec.channels,
    unitOf: view.unitOf,
    onChange: (names) => {
      spec.channels = names;
      view.changed();
      buildCharts(view).then(() => {
        const d = document.getElementById(`chart-pick-${i}`);
        if (d) d.open = true;
      });
    },
  });
  const lockLabel = el(
    "label",
    { class: "small ylock", title: "Keep this chart's y range (zoom it in y to set the range)" },
    lock,
    " lock y",
  );
  chart.node = el("div", { class: "chart-cell" }, el("div", { class: "chart-tools" }, picker, lockLabel, drop), box);
  return chart;
}

async function buildCharts(view) {
  for (const c of view.charts) c.purge();
  view.charts = view.layout.charts.map((spec, i) => chartCell(view, spec, i));
  view.chartGrid.replaceChildren(...view.charts.map((c) => c.node));
  view.addChartBtn.disabled = view.layout.charts.length >= MAX_CHARTS;
  await Promise.all(view.charts.map((c) => c.init()));
  setZoom(view, view.zoomRange); // a new chart joins the linked zoom
}

/** Linked x-zoom: zooming one chart zooms them all (and pauses following); a reset (double click) or Live resumes. */
function setZoom(view, range) {
  view.zoomRange = range;
  for (const c of view.charts) c.xRange = range;
  view.liveBtn.hidden = view.pausedNote.hidden = !range;
  view.dirty = true;
}

// Redraws are paced by their cost: a plotly redraw takes a fixed ~10-40 ms per chart, so each tick
// draws the charts due within a budget and the next tick waits at least twice as long as this one took;
// the charts never take more than about a third of the page's main thread, whatever the window.
function redraw(view, budgetMs = Infinity) {
  if (!view.layout) return;
  if (view.dirty) {
    view.dirty = false;
    view.due = [...view.due.filter((c) => view.charts.includes(c)), ...view.charts.filter((c) => !view.due.includes(c))];
  } // the ones left over go first
  const t0 = performance.now();
  while (view.due.length && performance.now() - t0 < budgetMs) view.due.shift().render(view.buffer, view.layout.windowS);
}

function mountDisplay(view) {
  view.windowBox.replaceChildren(
    el("span", { class: "small muted", text: "Window" }),
    windowSelect(view.layout.windowS, (w) => {
      view.layout.windowS = w;
      setZoom(view, null);
      view.changed();
    }),
  );
  buildTiles(view);
  return buildCharts(view);
}

function displayTools(view) {
  view.liveBtn = el("button", {
    class: "btn small live-btn",
    id: "charts-live",
    hidden: true,
    title: "Resume following live data (L)",
    text: "▶ Live",
  });
  view.pausedNote = el("span", {
    class: "paused-note",
    id: "paused-note",
    hidden: true,
    text: "Charts zoomed (linked) — data keep recording",
  });
  view.windowBox = el("span", { class: "window-box" });
  view.addTileBtn = smallBtn("tile-add", "Add a readout tile", "+ tile");
  view.addChartBtn = smallBtn("chart-add", "Add a strip chart", "+ chart");
  const resetLayoutBtn = smallBtn("layout-reset", "Back to the default tiles, charts and window", "Default layout");
  view.addTileBtn.addEventListener("click", () => {
    view.layout.tiles.push(view.layout.tiles[view.layout.tiles.length - 1] || "speed_rpm");
    view.changed();
    buildTiles(view);
  });
  view.addChartBtn.addEventListener("click", () => {
    view.layout.charts.push({ channels: ["speed_rpm"], yLock: null });
    view.changed();
    buildCharts(view);
  });
  resetLayoutBtn.addEventListener("click", () => {
    view.layout = clearLayout();
    setZoom(view, null);
    mountDisplay(view);
  });
  view.liveBtn.addEventListener("click", () => setZoom(view, null));
  return el(
    "div",
    { class: "charts-tools" },
    view.pausedNote,
    view.liveBtn,
    view.windowBox,
    view.addTileBtn,
    view.addChartBtn,
    resetLayoutBtn,
  );
}

/** The test hooks on `window.stats` that read the charts (tests/web, bench/bench_live_display.py). */
function statsHooks(stats, view) {
  stats.chartPoints = () => view.charts.map((c) => c.samples);
  stats.chartView = () =>
    view.charts.map((c) => ({
      channels: c.channels,
      drawn: c.drawn,
      xRange: c.container._fullLayout.xaxis.range.map(Number),
      yRange: c.yRangeNow(),
      yLock: c.yLock,
      traces: c.container.data.map((d) => d.name),
      title: c.container._fullLayout.title.text,
    }));
  stats.layout = () => view.layout;
  // for bench/bench_live_display.py: one full redraw of every chart, timed [ms], and the sample store
  stats.timeRedraw = () => {
    const t0 = performance.now();
    view.dirty = true;
    redraw(view);
    return performance.now() - t0;
  };
  stats.buffer = view.buffer;
}

/**
 * The display. Returns `head` (tiles and tools), `chartGrid`, `buffer`, `names()` (the channels it
 * shows), `follow()` (back to live, unzoomed), `init()` (loads plotly and the units, mounts the layout,
 * starts the redraw loop) and `dispose()`.
 */
export function displayPanel(store) {
  const unitMap = {};
  const view = {
    buffer: new LiveBuffer(),
    layout: null,
    names: [],
    unitOf: (n) => unitMap[n] || "-",
    dirty: true,
    tiles: [],
    charts: [],
    due: [],
    zoomRange: null,
    readouts: el("div", { class: "readouts", id: "readouts" }),
    chartGrid: el("div", { class: "chart-grid", id: "chart-grid" }),
    changed: () => {
      saveLayout(view.layout);
      view.dirty = true;
    },
  };
  const head = el("div", { class: "charts-head" }, view.readouts, displayTools(view));
  let flushTimer = null;
  function redrawLoop() {
    const t0 = performance.now();
    redraw(view, FRAME_BUDGET_MS);
    flushTimer = setTimeout(redrawLoop, Math.max(FLUSH_MS, 2 * (performance.now() - t0)));
  }
  store.subscribe("state", (ls) => view.readouts.classList.toggle("safe", ls.state === "safe"));
  store.subscribe("frame", ({ t, channels }) => {
    view.buffer.push(t, channels);
    view.dirty = true;
    paintTiles(view);
  });
  store.subscribe("newSession", () => {
    view.buffer.clear();
    setZoom(view, null);
    paintTiles(view);
  });
  statsHooks(store.stats, view);
  return {
    head,
    chartGrid: view.chartGrid,
    names: () => view.names,
    follow: () => setZoom(view, null),
    async init() {
      const [, u] = await Promise.all([loadPlotly(), units()]);
      Object.assign(unitMap, u);
      // every streamed channel but the bit fields can be shown
      view.names = Object.keys(u).filter((n) => !["flags", "dyno_mode"].includes(n));
      view.layout = loadLayout(new Set(view.names));
      await mountDisplay(view);
      store.stats.chartsReady = true;
      redrawLoop();
    },
    dispose() {
      clearTimeout(flushTimer);
      for (const c of view.charts) c.purge();
    },
  };
}
