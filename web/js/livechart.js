// A live strip chart of the console: chosen channels over the chosen time window, drawn from the
// page's LiveBuffer with a bounded number of points per trace, an optional y-axis lock, and an
// x-zoom that the page links across every chart.
import { loadPlotly, baseLayout, plotConfig, niceName, COLORS } from "./charts.js";

/** Most points a trace is drawn with (min/max pairs), whatever the window's length. */
export const MAX_POINTS_PER_TRACE = 1600;
/** Least room between the title and a legend beside it [px]; the top margin a legend row of its own adds [px]
 *  (the title is pinned 4 px from the top and is 15 px tall, a legend row with its padding about 29 px). */
const LEGEND_GAP_PX = 16,
  LEGEND_ROW_PX = 20;

const QUANTITY = {
  rpm: "speed",
  Nm: "torque",
  deg: "angle",
  A: "current",
  V: "voltage",
  kPa: "pressure",
  "g/s": "air flow",
  s: "time",
};

/** Title and y-axis label of a set of channels, units included. */
export function chartLabels(names, unitOf) {
  const units = [...new Set(names.map((n) => unitOf(n)))];
  const title = names.length ? names.map(niceName).join(", ") : "no channel chosen";
  // one unit: the quantity ("pressure [kPa]"), short enough for a strip chart's height (the title names the channels);
  // "manifold pressure [kPa]" did not fit
  const yTitle = units.length === 1 ? `${QUANTITY[units[0]] || "value"} [${units[0]}]` : `value [${units.join(", ")}]`;
  return { title: title.length > 70 ? `${title.slice(0, 67)}…` : title, yTitle };
}

export class LiveChart {
  /**
   * @param {HTMLElement} container
   * @param {{channels: string[], yLock: number[]|null, unitOf: (n: string) => string, onXZoom: (r: number[]|null) => void,
   *          onYLock: (r: number[]|null) => void, placeholder: string}} opts
   */
  constructor(container, { channels, yLock = null, unitOf, onXZoom, onYLock, placeholder }) {
    this.container = container;
    this.channels = channels;
    this.yLock = yLock;
    this.unitOf = unitOf;
    this.onXZoom = onXZoom;
    this.onYLock = onYLock;
    this.placeholder = placeholder;
    this.xRange = null; // a zoomed (paused) x range, or null: follow the newest samples
    this.legendRow = false; // the legend has a row of its own under the title (beside it, it would overlap it)
    this.ready = false;
    this.drawn = 0; // points per trace drawn last
    this.samples = 0; // samples in the window drawn last
  }

  async init() {
    await loadPlotly();
    await window.Plotly.newPlot(this.container, [], this._layout(null, false), plotConfig);
    this.container.on("plotly_relayout", (ev) => {
      if (this._programmatic) return;
      if (ev["xaxis.range[0]"] !== undefined || Array.isArray(ev["xaxis.range"])) {
        const r = ev["xaxis.range"] || [ev["xaxis.range[0]"], ev["xaxis.range[1]"]];
        this.onXZoom([Number(r[0]), Number(r[1])]);
      } else if (ev["xaxis.autorange"] === true) this.onXZoom(null);
      if (this.yLock && (ev["yaxis.range[0]"] !== undefined || Array.isArray(ev["yaxis.range"]))) {
        const r = ev["yaxis.range"] || [ev["yaxis.range[0]"], ev["yaxis.range[1]"]];
        this.yLock = [Number(r[0]), Number(r[1])]; // a locked axis keeps what the operator zoomed it to
        this.onYLock(this.yLock);
      }
    });
    this.ready = true;
  }

  _layout(xRange, hasData) {
    const { title, yTitle } = chartLabels(this.channels, this.unitOf);
    const layout = baseLayout({ title, yTitle, uirevision: "keep" }); // keeps the legend's hidden traces
    // the title is pinned to the top (not at a fraction of the chart's height, which varies with the window);
    // the legend sits on the plot's top edge: right-aligned beside the title, or left-aligned in a row below it
    layout.title = { ...layout.title, y: 1, yref: "container", yanchor: "top", pad: { t: 4 } };
    layout.legend = this.legendRow
      ? { ...layout.legend, x: 0, xanchor: "left", y: 1, yanchor: "bottom" }
      : { ...layout.legend, x: 1, xanchor: "right", y: 1, yanchor: "bottom" };
    if (this.legendRow) layout.margin = { ...layout.margin, t: layout.margin.t + LEGEND_ROW_PX };
    // the axes are the page's (window, linked zoom, lock): a new axis uirevision per draw makes plotly take them
    this.rev = (this.rev || 0) + 1;
    layout.xaxis = { ...layout.xaxis, autorange: false, range: xRange || [0, 1], uirevision: this.rev };
    layout.yaxis = this.yLock
      ? { ...layout.yaxis, autorange: false, range: this.yLock, uirevision: this.rev }
      : { ...layout.yaxis, autorange: true, uirevision: this.rev };
    if (!hasData)
      layout.annotations = [
        {
          text: this.placeholder,
          showarrow: false,
          xref: "paper",
          yref: "paper",
          x: 0.5,
          y: 0.5,
          font: { size: 13, color: "#6b7889" },
        },
      ];
    return layout;
  }

  /** The y range plotly shows now (autoranged or locked). */
  yRangeNow() {
    const ax = this.container._fullLayout && this.container._fullLayout.yaxis;
    return ax ? ax.range.map(Number) : null;
  }

  setLock(on) {
    this.yLock = on ? this.yRangeNow() : null;
    this.onYLock(this.yLock);
  }

  /** Draw [tEnd - windowS, tEnd] (or the zoomed range) from the buffer; returns the points drawn. */
  render(buffer, windowS) {
    if (!this.ready) return 0;
    const tEnd = buffer.lastT;
    const has = tEnd !== null;
    const range = this.xRange || (has ? [Math.max(0, tEnd - windowS), Math.max(windowS, tEnd)] : [0, windowS]);
    // a zoomed chart is redrawn only when what it shows changes (not on every flush)
    const key = this.xRange ? JSON.stringify([range, this.channels, this.yLock, has && tEnd < range[1] ? tEnd : null]) : null;
    if (key && key === this._key) return this.drawn;
    this._key = key;
    const { x, ys, n } = has
      ? buffer.window(this.channels, range[0], range[1], MAX_POINTS_PER_TRACE)
      : { x: [], ys: this.channels.map(() => []), n: 0 };
    this.samples = n;
    const traces = this.channels.map((name, i) => ({
      type: "scatter",
      mode: "lines",
      name: `${niceName(name)} [${this.unitOf(name)}]`,
      x,
      y: ys[i],
      line: {
        width: 1.5,
        color: COLORS[i % COLORS.length],
        dash: name.endsWith("setpoint_rpm") || name.endsWith("command_deg") ? "dot" : undefined,
      },
      hovertemplate: `%{y:.2f} ${this.unitOf(name)}<extra>${niceName(name)}</extra>`,
    }));
    const layout = this._layout(range, has);
    if (!this.yLock && has) {
      const flat = flatRange(ys);
      if (flat) layout.yaxis = { ...layout.yaxis, autorange: false, range: flat };
    }
    this._programmatic = true;
    window.Plotly.react(this.container, traces, layout, plotConfig)
      .then(() => this._placeLegend(layout.margin.r))
      .finally(() => {
        this._programmatic = false;
      })
      .then((moved) => {
        if (moved) {
          this._key = null;
          this.render(buffer, windowS);
        }
      });
    this.drawn = x.length;
    return x.length;
  }

  /** Whether the legend moved (beside the title or in a row of its own) after the draw just made.
   *  Its width is the same in both places, so the choice does not flip back on the next draw. */
  _placeLegend(marginRightPx) {
    const title = this.container.querySelector(".gtitle"),
      legend = this.container.querySelector(".legend");
    if (!title || !legend) return false;
    const plotRight = this.container.getBoundingClientRect().right - marginRightPx;
    const row = title.getBoundingClientRect().right + LEGEND_GAP_PX + legend.getBoundingClientRect().width > plotRight;
    if (row === this.legendRow) return false;
    this.legendRow = row;
    return true;
  }

  purge() {
    if (window.Plotly) window.Plotly.purge(this.container);
  }
}

/** A nearly flat window gets a y span of at least 0.2 % of its level (and 0.1), so the axis does not
 *  tick in the signal's last digits (a steady -147.27 A read as "...83560546 A"); null otherwise. */
function flatRange(ys) {
  let lo = Infinity,
    hi = -Infinity;
  for (const y of ys)
    for (const v of y)
      if (v !== null && Number.isFinite(v)) {
        if (v < lo) lo = v;
        if (v > hi) hi = v;
      }
  if (!(hi >= lo)) return null;
  const mid = (lo + hi) / 2,
    minSpan = Math.max(2e-3 * Math.abs(mid), 0.1); // 0.1 rpm, Nm, deg, A or kPa at least
  return hi - lo < minSpan ? [mid - minSpan / 2, mid + minSpan / 2] : null;
}
