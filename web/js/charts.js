// plotly.js helpers: loading the vendored bundle, the console theme, live strip charts and static plots.
import { api } from "./api.js";
import { el } from "./ui.js";

let plotlyPromise = null;
/** Load plotly.js from the server's versioned vendor URL (never a CDN). */
export function loadPlotly() {
  if (window.Plotly) return Promise.resolve(window.Plotly);
  return (plotlyPromise ??= api.meta().then(
    (meta) =>
      new Promise((resolve, reject) => {
        const s = document.createElement("script");
        s.src = meta.plotly_url;
        s.onload = () => resolve(window.Plotly);
        s.onerror = () => {
          plotlyPromise = null;
          reject(new Error(`could not load ${meta.plotly_url}`));
        };
        document.head.append(s);
      }),
  ));
}

export const COLORS = ["#4cc9f0", "#f9a03f", "#7bd389", "#f25f5c", "#b388eb", "#ffd166", "#5dd9c1", "#ef8fd0"];

export function units() {
  return api.meta().then((m) => Object.fromEntries(m.channels.map((c) => [c.name, c.unit])));
}

const NICE = {
  speed_rpm: "speed",
  speed_measured_rpm: "speed (measured)",
  speed_setpoint_rpm: "speed setpoint",
  speed_error_rpm: "speed error",
  throttle_command_deg: "throttle command",
  throttle_deg: "throttle (actual)",
  engine_torque_nm: "engine torque",
  indicated_torque_nm: "indicated torque",
  pumping_torque_nm: "pumping torque",
  friction_torque_nm: "friction torque",
  dyno_torque_nm: "dyno torque",
  dyno_current_a: "dyno current",
  dyno_voltage_v: "dyno voltage",
  dyno_control_voltage_v: "dyno control voltage",
  dyno_voltage_demand_v: "dyno voltage demand",
  manifold_pressure_kpa: "manifold pressure",
  boost_pressure_kpa: "boost pressure",
  exhaust_pressure_kpa: "exhaust pressure",
  throttle_air_flow_gps: "throttle air flow",
  cylinder_air_flow_gps: "cylinder air flow",
  load_torque_nm: "load torque demand",
  torque_flange_nm: "flange torque",
  dyno_mode: "dyno mode",
  flags: "flags",
};
export const niceName = (ch) => NICE[ch] || ch;

export function baseLayout({ title, yTitle, xTitle = "time [s]", uirevision = "keep" }) {
  return {
    title: { text: title, font: { size: 13 }, x: 0.01, xanchor: "left", y: 0.97 },
    paper_bgcolor: "#151b24",
    plot_bgcolor: "#0f141b",
    font: { color: "#c9d3df", family: "Inter, system-ui, sans-serif", size: 11 },
    margin: { l: 58, r: 12, t: 30, b: 38 },
    xaxis: { title: { text: xTitle, standoff: 4 }, gridcolor: "#26303d", zerolinecolor: "#394555", autorange: true },
    yaxis: { title: { text: yTitle, standoff: 4 }, gridcolor: "#26303d", zerolinecolor: "#394555", autorange: true },
    legend: { orientation: "h", x: 1, xanchor: "right", y: 1.13, bgcolor: "rgba(0,0,0,0)", font: { size: 10 } },
    hovermode: "x unified",
    hoverlabel: { bgcolor: "#1f2833", font: { color: "#e7edf4" } },
    uirevision,
    showlegend: true,
  };
}

// On touch screens plotly shows its toolbar permanently, over titles and legends; there it
// is left out (pinch zooms, double tap resets).
export const plotConfig = {
  responsive: true,
  displaylogo: false,
  modeBarButtonsToRemove: ["lasso2d", "select2d"],
  ...(window.matchMedia("(hover: none)").matches ? { displayModeBar: false } : {}),
};

/**
 * A live strip chart: a few channels against sim time, extended at ~10 Hz from buffered stream
 * samples, keeping the last `windowS` seconds.  Zooming pauses it (the user's view is kept through
 * layout.uirevision); live() resumes.  Data keep accumulating while paused.
 */
export class StripChart {
  constructor(
    container,
    { title, yTitle, channels, windowS = 30, rateHz = 100, onPauseChange, traceType = "scatter", placeholder },
  ) {
    this.traceType = traceType;
    this.container = container;
    this.channels = channels;
    this.maxPoints = Math.ceil(windowS * rateHz);
    this.title = title;
    this.yTitle = yTitle;
    this.t = [];
    this.y = channels.map(() => []);
    this.pendT = [];
    this.pendY = channels.map(() => []);
    this.paused = false;
    this.rev = 1;
    this.onPauseChange = onPauseChange;
    this.placeholder = placeholder;
    this.ready = false;
  }

  async init() {
    const Plotly = await loadPlotly();
    const traces = this.channels.map((ch, i) => ({
      type: this.traceType,
      mode: "lines",
      name: niceName(ch.name),
      x: [],
      y: [],
      line: { width: 1.5, color: ch.color || COLORS[i % COLORS.length], dash: ch.dash },
      hovertemplate: `%{y:.2f} ${ch.unit || ""}<extra>${niceName(ch.name)}</extra>`,
    }));
    this.layout = baseLayout({ title: this.title, yTitle: this.yTitle, uirevision: this.rev });
    this.layout.annotations = [
      {
        text: this.placeholder || "waiting for data",
        showarrow: false,
        xref: "paper",
        yref: "paper",
        x: 0.5,
        y: 0.5,
        font: { size: 13, color: "#6b7889" },
      },
    ];
    await Plotly.newPlot(this.container, traces, this.layout, plotConfig);
    this.container.on("plotly_relayout", (ev) => {
      if (this._programmatic) return;
      const zoomed = Object.keys(ev).some((k) => k.startsWith("xaxis.range") || k.startsWith("yaxis.range"));
      const reset = ev["xaxis.autorange"] === true;
      if (zoomed && !this.paused) this.setPaused(true);
      else if (reset && this.paused) this.live();
    });
    this.ready = true;
  }

  push(t, cols) {
    this.pendT.push(...t);
    this.channels.forEach((ch, i) => {
      const v = cols[ch.name];
      if (v) this.pendY[i].push(...v);
      else this.pendY[i].push(...t.map(() => null));
    });
  }

  /** Move buffered samples into the chart (called by the page's ~10 Hz flush timer). */
  flush() {
    if (!this.ready || !this.pendT.length) return 0;
    const t = this.pendT,
      ys = this.pendY;
    this.pendT = [];
    this.pendY = this.channels.map(() => []);
    this.t.push(...t);
    ys.forEach((y, i) => this.y[i].push(...y));
    if (this.t.length > this.maxPoints * 1.5) {
      const cut = this.t.length - this.maxPoints;
      this.t.splice(0, cut);
      this.y.forEach((y) => y.splice(0, cut));
    }
    if (this.layout.annotations) {
      delete this.layout.annotations;
      this._programmatic = true;
      window.Plotly.relayout(this.container, { annotations: [] }).finally(() => {
        this._programmatic = false;
      });
    }
    if (this.paused) return 0;
    const idx = this.channels.map((_, i) => i);
    window.Plotly.extendTraces(this.container, { x: idx.map(() => t), y: ys }, idx, this.maxPoints);
    this._fitFlat();
    return t.length;
  }

  /** A nearly flat window gets a y span of at least 0.2 % of its level (and 0.1), so the axis does not
   *  tick in the signal's last digits (a steady -147.27 A read as "...83560546 A"). */
  _fitFlat() {
    let lo = Infinity,
      hi = -Infinity;
    for (const y of this.y) {
      for (let k = Math.max(0, y.length - this.maxPoints); k < y.length; k++) {
        const v = y[k];
        if (v !== null && Number.isFinite(v)) {
          if (v < lo) lo = v;
          if (v > hi) hi = v;
        }
      }
    }
    if (!(hi >= lo)) return;
    const mid = (lo + hi) / 2,
      minSpan = Math.max(2e-3 * Math.abs(mid), 0.1); // 0.1 rpm, Nm, deg, A or kPa at least
    const want = hi - lo < minSpan ? [mid - minSpan / 2, mid + minSpan / 2] : null;
    const have = this._flatRange;
    if (!want && !have) return;
    if (want && have && Math.abs(want[0] - have[0]) < 0.25 * minSpan) return;
    this._flatRange = want;
    this._programmatic = true;
    window.Plotly.relayout(this.container, want ? { "yaxis.range": want } : { "yaxis.autorange": true }).finally(() => {
      this._programmatic = false;
    });
  }

  setPaused(p) {
    this.paused = p;
    this.onPauseChange && this.onPauseChange(p);
  }

  /** Resume following the data: redraw from the kept samples with autorange (new uirevision). */
  live() {
    if (!this.ready) return;
    this.rev += 1;
    this._flatRange = null;
    const n = this.maxPoints;
    const t = this.t.slice(-n);
    this._programmatic = true;
    window.Plotly.react(
      this.container,
      this.channels.map((ch, i) => ({
        ...this.container.data[i],
        x: t,
        y: this.y[i].slice(-n),
      })),
      {
        ...this.layout,
        uirevision: this.rev,
        xaxis: { ...this.layout.xaxis, autorange: true },
        yaxis: { ...this.layout.yaxis, autorange: true },
      },
    ).finally(() => {
      this._programmatic = false;
    });
    this.setPaused(false);
  }

  clear() {
    this.t = [];
    this.y = this.channels.map(() => []);
    this.pendT = [];
    this.pendY = this.channels.map(() => []);
    if (this.ready) this.live();
  }

  pointCount() {
    return this.container.data ? this.container.data[0].x.length : 0;
  }
}

/** A static plot of named channels (signals endpoint response or compare overlays). */
export async function plotChannels(container, { title, yTitle, y2Title, series, xTitle }) {
  const Plotly = await loadPlotly();
  const traces = series.map((s, i) => ({
    type: s.x.length > 5000 ? "scattergl" : "scatter",
    mode: "lines",
    name: s.name,
    x: s.x,
    y: s.y,
    line: { width: 1.4, color: s.color || COLORS[i % COLORS.length], dash: s.dash },
    yaxis: s.y2 ? "y2" : "y",
    hovertemplate: `%{y:.3f} ${s.unit || ""}<extra>${s.name}</extra>`,
  }));
  const layout = titledLayout({ title, yTitle, xTitle });
  if (series.some((s) => s.y2)) {
    layout.yaxis2 = {
      title: { text: y2Title, standoff: 4 },
      overlaying: "y",
      side: "right",
      gridcolor: "rgba(0,0,0,0)",
      zeroline: false,
      automargin: true,
    };
    layout.margin = { ...layout.margin, r: 56 };
  }
  if (!series.length || series.every((s) => !s.x.length)) {
    layout.annotations = [
      { text: "no data", showarrow: false, xref: "paper", yref: "paper", x: 0.5, y: 0.5, font: { size: 14, color: "#7d8a99" } },
    ];
  }
  await drawTitled(container, traces, layout);
}

export function chartBox(cls = "") {
  return el("div", { class: `chart ${cls}` });
}

export function purge(root) {
  if (!window.Plotly) return;
  for (const node of root.querySelectorAll(".js-plotly-plot")) window.Plotly.purge(node);
}

/**
 * A static plot from raw plotly traces on the console theme: `layout` is merged over
 * baseLayout({title, xTitle, yTitle}) (axis objects merged one level deep).
 */
export async function plotFigure(container, { title, xTitle, yTitle, traces, layout = {} }) {
  const Plotly = await loadPlotly();
  const base = titledLayout({ title, yTitle, xTitle });
  const merged = { ...base, ...layout, margin: { ...base.margin, ...layout.margin } };
  for (const ax of ["xaxis", "yaxis"])
    if (layout[ax]) merged[ax] = { ...base[ax], ...layout[ax], title: layout[ax].title || base[ax].title };
  for (const ax of ["xaxis2", "yaxis2"])
    if (layout[ax])
      merged[ax] = {
        gridcolor: "#26303d",
        zerolinecolor: "#394555",
        ...layout[ax],
        title: { standoff: 4, ...(layout[ax].title || {}) },
      };
  // a right-hand axis needs room for its tick labels and title: the base right margin (12 px) has none.
  // automargin grows each margin to what the axis draws (ticks and title), so nothing is clipped at any width.
  merged.yaxis = { ...merged.yaxis, automargin: true };
  if (merged.yaxis2) {
    merged.yaxis2 = { automargin: true, ...merged.yaxis2 };
    if (!layout.margin) merged.margin = { ...merged.margin, r: 20 };
  }
  if (!traces.length || traces.every((t) => !(t.x || []).length)) {
    merged.annotations = [
      ...(merged.annotations || []),
      { text: "no data", showarrow: false, xref: "paper", yref: "paper", x: 0.5, y: 0.5, font: { size: 14, color: "#7d8a99" } },
    ];
  }
  await drawTitled(container, traces, merged);
}

/** Space between the title's drawn box and the legend's [px]. */
const LEGEND_GAP_PX = 4;

/** baseLayout for a static plot: the title pinned to the top, the legend in rows of its own under it, on the plot's top edge. */
function titledLayout(labels) {
  const base = baseLayout(labels);
  base.title = { ...base.title, y: 1, yref: "container", yanchor: "top", pad: { t: 8 } };
  base.legend = { ...base.legend, x: 0, xanchor: "left", y: 1, yanchor: "bottom" };
  return base;
}

/**
 * Draw a titledLayout plot, then after every draw (a resize included) make the top margin hold the title and the
 * legend's rows as drawn: how many rows a legend wraps to depends on the plot's width, known only once it is drawn.
 */
async function drawTitled(container, traces, layout) {
  await window.Plotly.react(container, traces, layout, plotConfig);
  // once per plot: a purged and redrawn container has lost its listeners, so the old one is dropped and added again
  const fit = legendFitters.get(container) || (() => fitLegendRow(container));
  legendFitters.set(container, fit);
  container.removeListener("plotly_afterplot", fit);
  container.on("plotly_afterplot", fit);
  await fitLegendRow(container);
}

/** Each static plot's plotly_afterplot handler (fitLegendRow on that plot). */
const legendFitters = new WeakMap();

/** Set the top margin to the title's and the legend's drawn heights when it differs from them (a no-op once it fits). */
function fitLegendRow(container) {
  const title = container.querySelector(".gtitle"),
    legend = container.querySelector(".legend rect.bg"),
    top = container.getBoundingClientRect().top;
  if (!legend || !container._fullLayout) return Promise.resolve();
  const titleBottomPx = title ? title.getBoundingClientRect().bottom - top : 0;
  const needPx = Math.ceil(titleBottomPx + LEGEND_GAP_PX + legend.getBoundingClientRect().height);
  if (Math.abs(needPx - container.layout.margin.t) < 1) return Promise.resolve();
  return window.Plotly.relayout(container, { "margin.t": needPx });
}
