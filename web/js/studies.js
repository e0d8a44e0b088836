// Result panels of the study run kinds (identification, validation, cruise, paper).
// Used by the kind pages (after a run) and by the run view (#/runs/<id>), so history deep links
// show the same panels.  Everything shown is read from the run's summary and stored channels;
// the paper's published numbers come from /api/meta (engine_core.paper) and are cited in captions.
import { api } from "./api.js";
import { el, fmt, fmtSig } from "./ui.js";
import { plotFigure, loadPlotly } from "./charts.js";

export const STUDY_KINDS = ["identification", "validation", "cruise", "paper"];

/** The paper's own figures (Özkan & Erbatur 2026: §4 fit %, Tables 5–9), served by the server (engine_core.paper). */
const paperFigures = () => api.meta().then((m) => m.paper_figures);
export const PAPER_CITE = "Özkan & Erbatur (2026)";
export const PAPER_RAMPS = {
  ramp_up: { type: "ramp", start_nm: 10, end_nm: 70, start_s: 2, end_s: 12 },
  ramp_down: { type: "ramp", start_nm: 70, end_nm: 10, start_s: 2, end_s: 12 },
};

export const METHOD_NAMES = { ss: "State space (N4SID)", narx: "NARX", hw: "Hammerstein–Wiener", tf: "Transfer function" };
export const METHOD_SHORT = { ss: "SS", narx: "NARX", hw: "HW", tf: "TF" };
export const METHOD_COLORS = { ss: "#4cc9f0", narx: "#f9a03f", hw: "#7bd389", tf: "#b388eb" };
export const CONTROLLER_NAMES = {
  fixed_pid: "Fixed PID",
  gain_scheduled: "Gain-scheduled PID",
  gain_scheduled_dob: "Gain-scheduled PID + DOB",
  gain_scheduled_dob_measured: "Gain-scheduled PID + DOB (measured torque)",
  gain_scheduled_matched_ms: "GS PID at the DOB's Ms",
};
const CONTROLLER_SHORT = {
  fixed_pid: "Fixed PID",
  gain_scheduled: "GS PID",
  gain_scheduled_dob: "GS PID + DOB",
  gain_scheduled_dob_measured: "GS PID + DOB (meas.)",
  gain_scheduled_matched_ms: "GS PID @ DOB's Ms",
};
export const CONTROLLER_COLORS = {
  fixed_pid: "#f25f5c",
  gain_scheduled: "#f9a03f",
  gain_scheduled_dob: "#4cc9f0",
  gain_scheduled_dob_measured: "#7bd389",
  gain_scheduled_matched_ms: "#b388eb",
};
const ratioCell = (ours, ref) =>
  ref === undefined || ref === null || !ref || ours === null || ours === undefined
    ? { num: null }
    : { num: ours / ref, d: 2, suffix: "×", cls: "ratio" };
/** The one-sentence explanations of the largest ours-vs-paper gaps (summary.comparison_notes). */
const notesList = (notes, keys, id) => {
  const items = keys.filter((k) => notes?.[k]).map((k) => el("li", { "data-note": k, text: notes[k] }));
  return items.length ? el("ul", { class: "comparison-notes small", id }, items) : null;
};
export const SEQUENCE_NAMES = {
  full_range: "Full-range steps",
  "60_74_nm": "60 → 74 Nm step",
  "63_64_nm": "63 → 64 Nm step",
  user: "User steps",
};
const MEASURED = "#e7edf4";
const NMP = "#ff4d4f";

// ---- data -----------------------------------------------------------------------------
/**
 * Channels of a finished study run, at most ~maxPoints samples: {t, channels: {name: [..]}}.
 * `run.channels` lists every channel the run stored (study channels included, with units) and the
 * signals endpoint serves any of them, so names the run did not store are skipped rather than
 * requested (the endpoint would 422).  A run without stored signals has an empty list: no request.
 * (The CSV-export fallback of earlier server versions is gone: the export holds exactly the listed
 * channels, so it could never supply a channel the list lacks.)
 */
export async function studySignals(run, names, maxPoints = 4000) {
  const listed = new Set((run.channels || []).map((c) => c.name));
  const wanted = names.filter((n) => n !== "time_s" && listed.has(n));
  if (!wanted.length) return { t: [], channels: {} };
  const sig = await api.signals(run.id, { channels: wanted, maxPoints });
  return { t: sig.t, channels: sig.channels };
}

// ---- small DOM helpers -------------------------------------------------------------------
const panel = (title, ...children) => el("section", { class: "panel study-panel" }, el("h2", { text: title }), ...children);
const chart = (id, cls = "") => el("div", { class: `chart ${cls}`, id });
const caption = (text) => el("p", { class: "muted small caption", text });
const flag = (text, cls) => el("span", { class: `flag ${cls}`, text });
/** A dashed reference line across a plot at ``y`` on axis ``yref``. */
const hline = (yref, y, text) => ({
  type: "line",
  xref: "paper",
  x0: 0,
  x1: 1,
  yref,
  y0: y,
  y1: y,
  line: { color: "#9aa7b6", width: 1, dash: "dash" },
  layer: "below",
  name: text,
});
/** The phase axis of a loop Bode: the delay's phase runs off at high frequency, so the range stops at −540 deg. */
const phaseRange = (phase) => {
  const lo = Math.min(...phase),
    hi = Math.max(...phase);
  return Number.isFinite(lo) ? { range: [Math.max(lo, -540) - 15, Math.min(hi, 180) + 15] } : {};
};
/** An Ms cell: the number, or "unstable" when a checked loop is (its Ms is then null: unbounded). */
const msCell = (ms, unstable, cls, bound = Infinity) =>
  ms === null && unstable > 0
    ? el(
        "span",
        { class: cls, title: `${unstable} checked loop(s) unstable: Ms unbounded` },
        flag(`unstable (${unstable})`, "bad"),
      )
    : { num: ms, d: 2, cls: `${cls} ${ms > bound ? "bad-num" : ""}` };
/** A worst Ms in a sentence: two decimals, "unstable" for null. */
const msText = (ms) => (ms === null ? "unstable" : fmt(ms, 2));

/** A table whose cells are Nodes/strings, or {num, d, cls, title} for right-aligned numbers. */
function tbl(headers, rows, { id, cls = "" } = {}) {
  const cell = (c) => {
    if (c && typeof c === "object" && !(c instanceof Node) && "num" in c) {
      return el("td", {
        class: `num ${c.cls || ""}`,
        title: c.title,
        text:
          c.num === null || c.num === undefined || Number.isNaN(c.num)
            ? "—"
            : (c.sig ? fmtSig(c.num, c.sig) : c.prec ? Number(c.num).toPrecision(c.prec) : fmt(c.num, c.d ?? 2)) +
              (c.suffix || ""),
      });
    }
    return el("td", {}, c ?? "—");
  };
  return el(
    "div",
    { class: "tbl-wrap" },
    el(
      "table",
      { class: `tbl study-tbl ${cls}`, id },
      el(
        "thead",
        {},
        el(
          "tr",
          {},
          headers.map((h) => el("th", { text: h })),
        ),
      ),
      el(
        "tbody",
        {},
        rows.map((r) => el("tr", r.attrs || {}, (r.cells || r).map(cell))),
      ),
    ),
  );
}

function tiles(items) {
  return el(
    "div",
    { class: "study-tiles" },
    items.map(([k, v, u]) =>
      el(
        "div",
        { class: "tile" },
        el("span", { class: "tile-k", text: k }),
        el("span", { class: "tile-v", text: v }),
        el("span", { class: "tile-u", text: u || "" }),
      ),
    ),
  );
}

const line = (name, x, y, color, { unit = "", line: ln = {}, ...rest } = {}) => ({
  type: "scatter",
  mode: "lines",
  name,
  x,
  y,
  line: { width: 1.5, color, ...ln },
  hovertemplate: `%{y:.3f} ${unit}<extra>${name}</extra>`,
  ...rest,
});

function bandLines(band, x0, x1) {
  return [
    {
      type: "scatter",
      mode: "lines",
      name: "99 % confidence band",
      x: [x0, x1],
      y: [band, band],
      line: { color: "#9aa7b6", dash: "dash", width: 1 },
      hoverinfo: "skip",
      legendgroup: "band",
    },
    {
      type: "scatter",
      mode: "lines",
      name: "99 % band",
      x: [x0, x1],
      y: [-band, -band],
      line: { color: "#9aa7b6", dash: "dash", width: 1 },
      hoverinfo: "skip",
      legendgroup: "band",
      showlegend: false,
    },
  ];
}

// ---- identification ---------------------------------------------------------------------
function isNmp(z, plane) {
  return plane === "s" ? z[0] > 1e-9 : Math.hypot(z[0], z[1]) > 1 + 1e-9;
}

/** The model board: every fitted model in one table (fit %, delay, converged, warnings). */
export function modelBoard(ident, { id = "model-board", compact = false } = {}) {
  const methods = Object.keys(ident.methods || {});
  const best = (key) => Math.max(...methods.map((m) => ident.methods[m][key] ?? -Infinity));
  const hi = (m, key) =>
    ident.methods[m][key] !== undefined && ident.methods[m][key] === best(key) && methods.length > 1 ? "best" : "";
  const rows = methods.map((m) => {
    const e = ident.methods[m];
    const plane = m === "tf" ? "s" : "z";
    const nmp = (e.zeros || []).filter((z) => isNmp(z, plane)).length;
    return {
      attrs: { "data-method": m },
      cells: [
        el(
          "span",
          { class: "method-name" },
          el("span", { class: "swatch", style: `background:${METHOD_COLORS[m]}` }),
          ` ${METHOD_NAMES[m] || m}`,
        ),
        { num: e.fit_percent_estimation, d: 2, cls: `fit-est ${hi(m, "fit_percent_estimation")}` },
        { num: e.fit_percent_chirp, d: 2, cls: `fit-chirp ${hi(m, "fit_percent_chirp")}` },
        { num: e.fit_percent_steps, d: 2, cls: `fit-steps ${hi(m, "fit_percent_steps")}` },
        e.input_delay_s === null || e.input_delay_s === undefined
          ? "—"
          : el("span", { class: "nowrap", text: `${fmt(1000 * e.input_delay_s, 0)} ms (${e.input_delay_samples} samples)` }),
        e.converged ? flag("yes", "ok") : flag("no", "bad"),
        e.zeros
          ? nmp
            ? flag(`non-minimum phase (${nmp} zero${nmp > 1 ? "s" : ""})`, "warn")
            : flag("minimum phase", "ok")
          : el("span", { class: "muted", text: "nonlinear" }),
        { num: e.elapsed_s, d: 2 },
        (e.warnings || []).length
          ? el("span", { class: "warn-text", text: e.warnings.join("; ") })
          : el("span", { class: "muted", text: "none" }),
      ],
    };
  });
  const headers = [
    "Model",
    "Fit estimation [%]",
    "Fit held-out chirp [%]",
    "Fit held-out steps [%]",
    "Input delay",
    "Converged",
    "Zeros",
    "Fit time [s]",
    "Warnings",
  ];
  if (compact)
    return tbl(
      headers.slice(0, 4),
      rows.map((r) => ({ attrs: r.attrs, cells: r.cells.slice(0, 4) })),
      { id, cls: "board" },
    );
  return tbl(headers, rows, { id, cls: "board" });
}

async function heldOutPlot(box, ident, record, { title } = {}) {
  const tr = (ident.held_out_traces || {})[record];
  if (!tr)
    return plotFigure(box, {
      title: title || `Held-out ${record} record`,
      xTitle: "time [s]",
      yTitle: "engine torque [Nm]",
      traces: [],
    });
  const methods = Object.keys(ident.methods).filter((m) => tr[m]);
  const traces = [
    line("measured (reconstructed)", tr.time_s, tr.measured_nm, MEASURED, { unit: "Nm", line: { width: 2 } }),
    ...methods.map((m) =>
      line(
        `${METHOD_SHORT[m]} — fit ${fmt(ident.methods[m][`fit_percent_${record}`], 1)} %`,
        tr.time_s,
        tr[m],
        METHOD_COLORS[m],
        { unit: "Nm", line: { dash: "dot" } },
      ),
    ),
  ];
  return plotFigure(box, {
    title: title || `Held-out ${record} record: simulated vs measured torque`,
    xTitle: "time [s]",
    yTitle: "engine torque [Nm]",
    traces,
  });
}

async function residualPlots(boxA, boxX, ident) {
  const methods = Object.keys(ident.methods);
  const r0 = ident.methods[methods[0]].residuals || {};
  const band = r0.band;
  const dec = ident.decimate_to_hz;
  const xTitle = `lag [samples${dec ? ` @ ${fmt(dec, 0)} Hz` : ""}]`;
  const ac = methods.map((m) => {
    const a = ident.methods[m].residuals.autocorrelation;
    return {
      ...line(METHOD_SHORT[m], a.map((_, k) => k).slice(1), a.slice(1), METHOD_COLORS[m]),
      mode: "lines+markers",
      marker: { size: 4 },
    };
  });
  const xc = methods.map((m) => {
    const a = ident.methods[m].residuals.input_cross_correlation;
    return {
      ...line(
        METHOD_SHORT[m],
        a.map((_, k) => k),
        a,
        METHOD_COLORS[m],
      ),
      mode: "lines+markers",
      marker: { size: 4 },
    };
  });
  const n = Math.max(...methods.map((m) => ident.methods[m].residuals.autocorrelation.length));
  await plotFigure(boxA, {
    title: "Residual autocorrelation (whiteness test, lags ≥ 1)",
    xTitle,
    yTitle: "correlation [-]",
    traces: [...ac, ...(band ? bandLines(band, 1, n - 1) : [])],
  });
  await plotFigure(boxX, {
    title: "Input–residual cross-correlation (independence test)",
    xTitle,
    yTitle: "correlation [-]",
    traces: [...xc, ...(band ? bandLines(band, 0, n - 1) : [])],
  });
}

async function bodePlot(box, ident) {
  const methods = Object.keys(ident.methods).filter((m) => ident.methods[m].bode);
  const traces = [];
  for (const m of methods) {
    const b = ident.methods[m].bode;
    traces.push({ ...line(METHOD_SHORT[m], b.frequency_hz, b.magnitude_db, METHOD_COLORS[m], { unit: "dB" }), legendgroup: m });
    traces.push({
      ...line(`${METHOD_SHORT[m]} phase`, b.frequency_hz, b.phase_deg, METHOD_COLORS[m], { unit: "deg" }),
      xaxis: "x2",
      yaxis: "y2",
      legendgroup: m,
      showlegend: false,
    });
  }
  await plotFigure(box, {
    title: "Bode diagram (throttle → torque)",
    xTitle: "",
    yTitle: "magnitude [dB]",
    traces,
    layout: {
      hovermode: "x unified",
      xaxis: { type: "log", title: { text: "" }, anchor: "y", showticklabels: false, matches: "x2" },
      yaxis: { domain: [0.54, 1], title: { text: "magnitude [dB]", standoff: 4 } },
      xaxis2: { type: "log", anchor: "y2", title: { text: "frequency [Hz]", standoff: 4 } },
      yaxis2: { domain: [0, 0.44], anchor: "x2", title: { text: "phase [deg]", standoff: 4 } },
    },
  });
}

async function poleZeroPlot(box, m, e) {
  const plane = m === "tf" ? "s" : "z";
  const poles = e.poles || [],
    zeros = e.zeros || [];
  const mp = zeros.filter((z) => !isNmp(z, plane)),
    nmp = zeros.filter((z) => isNmp(z, plane));
  const pt = (name, pts, symbol, color, extra = {}) => ({
    type: "scatter",
    mode: "markers",
    name,
    x: pts.map((p) => p[0]),
    y: pts.map((p) => p[1]),
    marker: { symbol, size: 11, color, line: { width: 2, color } },
    hovertemplate: `Re %{x:.4f}<br>Im %{y:.4f}<extra>${name}</extra>`,
    ...extra,
  });
  const traces = [];
  if (plane === "z") {
    const th = Array.from({ length: 181 }, (_, k) => (2 * Math.PI * k) / 180);
    traces.push({
      type: "scatter",
      mode: "lines",
      name: "unit circle",
      x: th.map(Math.cos),
      y: th.map(Math.sin),
      line: { color: "#6b7889", width: 1, dash: "dot" },
      hoverinfo: "skip",
    });
  }
  const nZeroPoles = poles.filter((p) => Math.hypot(p[0], p[1]) < 1e-12).length;
  traces.push(pt(`poles (${poles.length}${nZeroPoles ? `, ${nZeroPoles} at 0: delay` : ""})`, poles, "x-thin", METHOD_COLORS[m]));
  if (mp.length) traces.push(pt("zeros (minimum phase)", mp, "circle-open", METHOD_COLORS[m]));
  if (nmp.length)
    traces.push(
      pt(plane === "z" ? "non-minimum-phase zeros (|z| > 1)" : "non-minimum-phase zeros (Re > 0)", nmp, "circle-open", NMP, {
        marker: { symbol: "circle-open", size: 13, color: NMP, line: { width: 3, color: NMP } },
      }),
    );
  const layout = {
    hovermode: "closest",
    xaxis: { title: { text: plane === "z" ? "Re z [-]" : "Re s [1/s]", standoff: 4 }, zeroline: true },
    yaxis: {
      title: { text: plane === "z" ? "Im z [-]" : "Im s [1/s]", standoff: 4 },
      zeroline: true,
      ...(plane === "z" ? { scaleanchor: "x", scaleratio: 1 } : {}),
    },
  };
  await plotFigure(box, {
    title: `${METHOD_SHORT[m]} — ${plane === "z" ? "z-plane (discrete)" : "s-plane (continuous)"}`,
    traces,
    layout,
    xTitle: "",
    yTitle: "",
  });
}

/** Bode + pole-zero + board for an identification summary (no signals needed). */
async function modelAnalysis(root, ident, prefix) {
  const withPz = Object.keys(ident.methods).filter((m) => ident.methods[m].poles);
  const bode = chart(`${prefix}bode`, "tall");
  const pzGrid = el("div", { class: "plot-grid pz-grid" });
  const nmpNotes = withPz.flatMap((m) => {
    const plane = m === "tf" ? "s" : "z";
    const z = (ident.methods[m].zeros || []).filter((p) => isNmp(p, plane));
    return z.length
      ? [
          el(
            "li",
            {},
            el("strong", { text: `${METHOD_SHORT[m]}: ` }),
            `${z.length} non-minimum-phase zero${z.length > 1 ? "s" : ""} at ${z.map((p) => `${fmt(p[0], 3)} ${p[1] < 0 ? "−" : "+"} ${fmt(Math.abs(p[1]), 3)}j`).join(", ")}` +
              (plane === "z" ? ` (|z| = ${fmt(Math.hypot(...z[0]), 3)} > 1)` : "") +
              (m === "ss" ? " — as the paper remarks of its SS model." : "."),
          ),
        ]
      : [];
  });
  root.append(
    panel(
      "Frequency response and pole-zero maps",
      el(
        "div",
        { class: "plot-grid" },
        bode,
        el(
          "div",
          {},
          el("p", {
            class: "small",
            text: "Zeros outside the unit circle (z-plane) or in the right half plane (s-plane) are non-minimum phase, drawn in red.",
          }),
          nmpNotes.length
            ? el("ul", { class: "nmp-notes", id: `${prefix}nmp-notes` }, nmpNotes)
            : el("p", { class: "muted small", text: "All zeros are minimum phase." }),
          Object.keys(ident.methods).some((m) => !ident.methods[m].bode)
            ? caption("NARX is nonlinear: it has no frequency response or pole-zero map.")
            : null,
          caption(
            "SS and HW are discrete models (Ts = 1/decimation rate); TF is continuous with a separate input delay. HW shows its linear block.",
          ),
        ),
      ),
      pzGrid,
    ),
  );
  const boxes = withPz.map((m) => chart(`${prefix}pz-${m}`, "square"));
  boxes.forEach((b) => pzGrid.append(b));
  await bodePlot(bode, ident);
  for (let i = 0; i < withPz.length; i++) await poleZeroPlot(boxes[i], withPz[i], ident.methods[withPz[i]]);
}

/** "Validate these models": the Validate page with this run's SS / NARX / HW models picked. */
function validateLink(run) {
  const ids = (run.models || [])
    .filter((m) => /^(ss|narx|hw) @/.test(m.name || ""))
    .map((m) => m.id)
    .slice(0, 3);
  return ids.length
    ? el("a", {
        class: "btn small",
        id: "validate-these",
        href: `#/validate?models=${ids.map(encodeURIComponent).join(",")}`,
        text: "Validate these models in the torque loop →",
      })
    : null;
}

async function renderIdentification(root, run) {
  const s = run.summary || {};
  const methods = Object.keys(s.methods || {});
  if (!methods.length) {
    root.append(panel("Results", el("p", { class: "muted", text: "This run fitted no models." })));
    return;
  }
  const op = s.operating_point || {},
    rec = s.reconstruction || {};
  const cfgAmp = run.config?.excitation?.amplitude_deg;
  root.append(
    panel(
      "Experiment",
      tiles([
        ["Operating point", `${fmt(op.throttle_deg, 1)} deg · ${fmt(op.speed_rpm, 0)} rpm`, `${fmt(op.torque_nm, 1)} Nm`],
        ["Excitation amplitude", fmt(s.amplitude_deg, 3), `deg ${cfgAmp ? "(set)" : "(automatic)"}`],
        ["Settle time", fmt(s.settle_time_s, 2), "s"],
        ["Reconstruction RMS (filtered)", fmt(rec.filtered_rms_nm, 3), `Nm · fit ${fmt(rec.filtered_fit_percent, 1)} %`],
        ["Reconstruction RMS (raw)", fmt(rec.raw_rms_nm, 3), `Nm · fit ${fmt(rec.raw_fit_percent, 1)} %`],
        ["Elapsed", fmt(s.elapsed_s, 2), "s"],
      ]),
    ),
  );
  // model board
  const overlay = chart("board-overlay");
  const recSel = el(
    "select",
    { id: "board-record", "aria-label": "Record shown in the overlay" },
    Object.keys(s.held_out_traces || {}).map((k) => el("option", { value: k, text: `held-out ${k}` })),
    el("option", { value: "estimation", text: "estimation record" }),
  );
  root.append(
    panel(
      "Model board",
      modelBoard(s),
      caption(
        "Fit % = 100·(1 − ‖y − ŷ‖ / ‖y − mean y‖), simulated from rest on each record (best per column highlighted). Held-out records are the same band swept downwards (chirp) and throttle steps.",
      ),
      el("div", { class: "board-tools" }, el("label", {}, "Overlay ", recSel), validateLink(run)),
      overlay,
    ),
  );
  // signals
  const sigNames = [
    "throttle_command_deg",
    "speed_error_rpm",
    "torque_reconstructed_nm",
    "torque_true_filtered_nm",
    "engine_torque_nm",
    ...methods.map((m) => `${m}_simulated_nm`),
  ];
  const boxes = {
    thr: chart("plot-ident-throttle"),
    err: chart("plot-ident-error"),
    recon: chart("plot-ident-recon"),
    est: chart("plot-ident-est"),
  };
  const heldBoxes = Object.keys(s.held_out_traces || {}).map((k) => [k, chart(`plot-held-${k}`)]);
  const corrA = chart("plot-resid-auto"),
    corrX = chart("plot-resid-cross");
  root.append(
    panel(
      "Closed-loop experiment (estimation record)",
      el("div", { class: "plot-grid" }, boxes.thr, boxes.err, boxes.recon, boxes.est),
    ),
    ...(heldBoxes.length
      ? [
          panel(
            "Held-out validation records",
            el(
              "div",
              { class: "plot-grid" },
              heldBoxes.map(([, b]) => b),
            ),
          ),
        ]
      : []),
    panel(
      "Residual analysis",
      el("div", { class: "plot-grid" }, corrA, corrX),
      caption(
        "Residuals of the estimation record; correlations inside the dashed ±band (99 %) are consistent with white residuals independent of the input.",
      ),
    ),
  );
  await loadPlotly();
  let sig = null,
    sigErr = null;
  try {
    sig = await studySignals(run, sigNames);
  } catch (e) {
    sigErr = e;
  }
  const est = (sig && sig.channels) || {};
  const t = sig ? sig.t : [];
  await plotFigure(boxes.thr, {
    title: "Throttle command (excitation)",
    xTitle: "time [s]",
    yTitle: "throttle [deg]",
    traces: est.throttle_command_deg
      ? [line("throttle command [deg]", t, est.throttle_command_deg, "#f9a03f", { unit: "deg" })]
      : [],
  });
  await plotFigure(boxes.err, {
    title: "Dyno speed error",
    xTitle: "time [s]",
    yTitle: "speed error [rpm]",
    traces: est.speed_error_rpm ? [line("speed error [rpm]", t, est.speed_error_rpm, "#4cc9f0", { unit: "rpm" })] : [],
  });
  await plotFigure(boxes.recon, {
    title: `Torque reconstruction (Eq. 17) — RMS ${fmt(rec.filtered_rms_nm, 3)} Nm, fit ${fmt(rec.filtered_fit_percent, 1)} %`,
    xTitle: "time [s]",
    yTitle: "engine torque [Nm]",
    traces: [
      ["engine_torque_nm", "true torque (raw)", "#6b7889"],
      ["torque_true_filtered_nm", "true torque (filtered)", MEASURED],
      ["torque_reconstructed_nm", "reconstructed", "#f25f5c"],
    ]
      .filter(([n]) => est[n])
      .map(([n, name, c]) =>
        line(name, t, est[n], c, { unit: "Nm", line: n === "torque_reconstructed_nm" ? { dash: "dot" } : {} }),
      ),
  });
  const estTraces = est.torque_reconstructed_nm
    ? [
        line("measured (reconstructed)", t, est.torque_reconstructed_nm, MEASURED, { unit: "Nm", line: { width: 2 } }),
        ...methods
          .filter((m) => est[`${m}_simulated_nm`])
          .map((m) =>
            line(
              `${METHOD_SHORT[m]} — fit ${fmt(s.methods[m].fit_percent_estimation, 1)} %`,
              t,
              est[`${m}_simulated_nm`],
              METHOD_COLORS[m],
              { unit: "Nm", line: { dash: "dot" } },
            ),
          ),
      ]
    : [];
  await plotFigure(boxes.est, {
    title: "Estimation record: simulated vs measured torque",
    xTitle: "time [s]",
    yTitle: "engine torque [Nm]",
    traces: estTraces,
  });
  if (sigErr)
    boxes.thr.parentNode.after(el("p", { class: "form-error", text: `Signals could not be loaded: ${sigErr.message}` }));
  for (const [k, b] of heldBoxes) await heldOutPlot(b, s, k);
  const drawOverlay = async () => {
    if (recSel.value === "estimation")
      await plotFigure(overlay, {
        title: "Model overlay: estimation record",
        xTitle: "time [s]",
        yTitle: "engine torque [Nm]",
        traces: estTraces,
      });
    else await heldOutPlot(overlay, s, recSel.value, { title: `Model overlay: held-out ${recSel.value} record` });
  };
  recSel.addEventListener("change", drawOverlay);
  await drawOverlay();
  await residualPlots(corrA, corrX, s);
  await modelAnalysis(root, s, "");
}

// ---- validation ---------------------------------------------------------------------------
function flagsCell(e) {
  if (!e) return "—";
  const out = [];
  if (e.diverged) out.push(flag("diverged", "bad"));
  if (e.oscillating) out.push(flag("oscillating", "warn"));
  return out.length ? el("span", {}, out) : flag("ok", "ok");
}

/**
 * Our closed-loop RMSE per sequence and model beside the paper's Tables 5–7.  `tables` (PAPER_FIGURES.validation_tables)
 * says which table a sequence's figure is from and whether it is the test we ran: a ratio only for the same test.
 */
export function rmseTable(rmse, paper, { id = "rmse-table", tables = {} } = {}) {
  const rows = [];
  for (const [seq, per] of Object.entries(rmse || {})) {
    const tab = tables[seq];
    for (const [m, e] of Object.entries(per)) {
      const ref = paper?.[seq]?.[m]?.rmse_nm;
      const reported = ref !== undefined && ref !== null;
      rows.push({
        attrs: { "data-seq": seq, "data-method": m, class: e.diverged ? "row-bad" : e.oscillating ? "row-warn" : "" },
        cells: [
          SEQUENCE_NAMES[seq] || seq,
          el(
            "span",
            { class: "method-name" },
            el("span", { class: "swatch", style: `background:${METHOD_COLORS[m]}` }),
            ` ${METHOD_SHORT[m] || m}`,
          ),
          { num: e.rmse_nm, d: 4, cls: "ours" },
          flagsCell(e),
          { num: ref ?? null, d: 4, cls: "paper" },
          el("span", {
            class: `paper-test ${tab && !tab.same_test ? "warn-text" : "muted"}`,
            text: !tab
              ? "not in the paper"
              : tab.same_test
                ? `${tab.table}, the same steps`
                : `${tab.table}, the paper's own (unpublished) sequence`,
          }),
          !reported
            ? el("span", { class: "muted", text: "not reported" })
            : tab && !tab.same_test
              ? el("span", { class: "muted", text: "different test", title: "no ratio: the paper's sequence is not ours" })
              : el("span", { class: "ratio", text: `${fmt(e.rmse_nm / ref, 2)}×` }),
        ],
      });
    }
  }
  return tbl(["Sequence", "Model", "RMSE ours [Nm]", "Loop", "RMSE paper [Nm]", "Paper's test", "Ours / paper"], rows, {
    id,
    cls: "rmse",
  });
}

async function renderValidation(root, run) {
  const s = run.summary || {};
  const seqs = Object.keys(s.sequences || s.rmse || {});
  const methods = [...new Set(Object.values(s.rmse || {}).flatMap((per) => Object.keys(per)))];
  const stored = (s.model_ids || []).length > 0;
  const identified = s.identification && Object.keys(s.identification).length > 0;
  const op = s.operating_throttle_deg ?? run.config?.throttle_deg;
  const storedBox = stored ? el("div", { id: "stored-models-note", class: "notice stored-note" }) : null;
  const paper = await paperFigures();
  root.append(
    el(
      "div",
      { class: "two-col" },
      panel(
        "Closed-loop RMSE: ours vs the paper (Tables 5–7)",
        rmseTable(s.rmse, paper.validation, { tables: paper.validation_tables }),
        caption(
          `Ours: torque RMSE (Eq. 21) of each model's closed loop against the engine's (same PI, at the models' rate with the same one-sample delay as the engine's loop), this run, after the ${fmt(s.pre_roll_s, 0)} s pre-roll. ` +
            `Paper: ${PAPER_CITE}, Tables 5–7 (published values; "not reported" where the paper gives none, e.g. NARX in Tables 6–7). ` +
            "Tables 6 and 7 are the steps we run, so the ratio ours / paper is shown; Table 5 is for the paper's own full-range sequence, which it does not publish, so it is shown for reference without a ratio. " +
            "Flags: oscillating = sustained oscillation of the loop, diverged = the loop left the envelope.",
        ),
        notesList(s.comparison_notes, ["validation", "validation_rmse"], "validation-notes"),
      ),
      panel(
        "Loop and models",
        tiles([
          ["Operating throttle", fmt(op, 1), "deg"],
          ["PI gain Kp", fmt(s.pi?.kp_deg_per_nm, 4), "deg/Nm"],
          ["PI gain Ki", fmt(s.pi?.ki_deg_per_nm_s, 3), "deg/(Nm·s)"],
          [
            "PI",
            s.pi?.source === "tuned" ? `tuned, Ms ${fmt(s.pi?.ms, 2)}` : s.pi?.source || "—",
            s.pi?.source === "tuned" ? `bound ${fmt(s.pi?.ms_max, 2)} (SS model)` : "hand-set",
          ],
          ["Control period", fmt(1000 * (s.pi?.control_dt_s ?? NaN), 0), "ms"],
          ["Pre-roll", fmt(s.pre_roll_s, 1), "s"],
        ]),
        storedBox,
        identified ? modelBoard({ methods: s.identification }, { id: "validation-board", compact: true }) : null,
        caption(
          stored
            ? `No models were identified in this run: the stored models above (the operating point ${fmt(op, 1)} deg is theirs) each replaced the engine in the torque loop.`
            : "The models are identified at the operating point first (default experiment), then each replaces the engine in the torque loop.",
        ),
      ),
    ),
  );
  if (stored) await storedModelsNote(storedBox, run);
  const boxes = seqs.map((q) => chart(`plot-seq-${q}`));
  root.append(panel("Closed-loop torque: each model against the engine", el("div", { class: "plot-grid" }, boxes)));
  await loadPlotly();
  const names = ["torque_reference_nm", "engine_torque_nm", "sequence_index", ...methods.map((m) => `${m}_torque_nm`)];
  let sig;
  try {
    sig = await studySignals(run, names, 20000);
  } catch (e) {
    root.append(el("p", { class: "form-error", text: `Signals could not be loaded: ${e.message}` }));
    sig = { t: [], channels: {} };
  }
  const c = sig.channels;
  for (let j = 0; j < seqs.length; j++) {
    const idx = [];
    (c.sequence_index || []).forEach((v, i) => {
      if (v === j) idx.push(i);
    });
    const t0 = idx.length ? sig.t[idx[0]] : 0;
    const tt = idx.map((i) => sig.t[i] - t0);
    const take = (n) => idx.map((i) => c[n][i]);
    const traces = [];
    if (c.torque_reference_nm)
      traces.push(
        line("reference", tt, take("torque_reference_nm"), "#9aa7b6", { unit: "Nm", line: { dash: "dash", shape: "hv" } }),
      );
    if (c.engine_torque_nm)
      traces.push(line("engine (bench)", tt, take("engine_torque_nm"), MEASURED, { unit: "Nm", line: { width: 2 } }));
    for (const m of methods) {
      if (!c[`${m}_torque_nm`]) continue;
      const e = s.rmse[seqs[j]]?.[m];
      const tag = e ? ` — RMSE ${fmt(e.rmse_nm, 3)} Nm${e.diverged ? " (diverged)" : e.oscillating ? " (oscillating)" : ""}` : "";
      traces.push(
        line(`${METHOD_SHORT[m]}${tag}`, tt, take(`${m}_torque_nm`), METHOD_COLORS[m], { unit: "Nm", line: { dash: "dot" } }),
      );
    }
    await plotFigure(boxes[j], {
      title: `${SEQUENCE_NAMES[seqs[j]] || seqs[j]} (incl. ${fmt(s.pre_roll_s, 0)} s pre-roll)`,
      xTitle: "time [s]",
      yTitle: "torque [Nm]",
      traces,
    });
  }
}

/** Which stored models a validation run used: names (from the server, else the run's embedded copies) and their runs. */
async function storedModelsNote(box, run) {
  const ids = run.summary.model_ids || [];
  const embedded = run.config?.models || [];
  const infos = await Promise.all(
    ids.map((id, k) =>
      api
        .getModel(id)
        .then((m) => ({ id, name: m.name, run_id: m.run_id, method: m.data?.method }))
        .catch(() => ({ id, name: embedded[k]?.name || "", run_id: null, method: embedded[k]?.method, gone: true })),
    ),
  );
  box.replaceChildren(
    el("strong", { text: `Stored models validated (${ids.length}): ` }),
    el(
      "ul",
      { class: "stored-models" },
      infos.map((m) =>
        el(
          "li",
          { "data-model": m.id },
          m.method ? el("span", { class: "swatch", style: `background:${METHOD_COLORS[m.method] || "#6b7889"}` }) : null,
          " ",
          el("span", { class: "model-name", text: m.name || m.id }),
          " ",
          el("span", { class: "muted small", text: `(model ${m.id}) ` }),
          m.run_id
            ? el("a", { href: `#/runs/${m.run_id}`, text: `identified by run ${m.run_id.slice(0, 8)}` })
            : el("span", { class: "muted small", text: m.gone ? "no longer stored" : "" }),
        ),
      ),
    ),
  );
}

// ---- cruise -----------------------------------------------------------------------------
const POINT_COLORS = ["#4cc9f0", "#f9a03f", "#7bd389", "#b388eb", "#f25f5c", "#ffd166"];

/**
 * The phase shifted by whole turns so that it lies in (−360, 0] deg at the gain crossover (first |L| = 0 dB),
 * or at the lowest frequency when |L| never crosses 0 dB: the server unwraps from np.angle's (−180, 180] branch,
 * which puts e.g. a −190 deg loop at +170 deg.
 */
export function phaseForMargins(magDb, phaseDeg) {
  let i = magDb.findIndex((m, k) => k > 0 && magDb[k - 1] >= 0 !== m >= 0);
  if (i < 0) i = 0;
  const p = phaseDeg[i];
  if (!Number.isFinite(p)) return phaseDeg;
  const turns = Math.ceil(p / 360); // p - 360·turns in (−360, 0]
  return turns ? phaseDeg.map((v) => v - 360 * turns) : phaseDeg;
}

/** Open-loop L = C·P per scheduling point: PID alone (solid) and with the DOB (dotted); magnitude over phase. */
export async function loopBodePlot(box, design, dobModel = "") {
  const pts = (design.points || []).filter((p) => p.loop_bode);
  const traces = [];
  let lo = Infinity,
    hi = -Infinity;
  pts.forEach((p, j) => {
    const color = POINT_COLORS[j % POINT_COLORS.length];
    const lb = p.loop_bode;
    const at = `${fmt(p.throttle_deg, 1)} deg`;
    for (const [key, label, dash] of [
      ["pid", "PID", "solid"],
      ["pid_dob", "PID + DOB", "dot"],
    ]) {
      const b = lb[key];
      if (!b) continue;
      const name = `${at}: ${label}`;
      const group = `${j}-${key}`;
      traces.push({
        type: "scatter",
        mode: "lines",
        name,
        x: b.frequency_hz,
        y: b.magnitude_db,
        legendgroup: group,
        line: { color, dash, width: dash === "dot" ? 2.2 : 1.6 },
        hovertemplate: `%{x:.3g} Hz: %{y:.2f} dB<extra>${name}</extra>`,
      });
      const ph = phaseForMargins(b.magnitude_db, b.phase_deg);
      lo = Math.min(lo, ...ph);
      hi = Math.max(hi, ...ph);
      traces.push({
        type: "scatter",
        mode: "lines",
        name: `${name} phase`,
        x: b.frequency_hz,
        y: ph,
        xaxis: "x2",
        yaxis: "y2",
        legendgroup: group,
        showlegend: false,
        line: { color, dash, width: dash === "dot" ? 2.2 : 1.6 },
        hovertemplate: `%{x:.3g} Hz: %{y:.1f} deg<extra>${name}</extra>`,
      });
    }
  });
  await plotFigure(box, {
    title: `Open loop L = C·P per scheduling point: PID (solid) and PID + DOB (dotted)${dobModel ? ` — ${dobModel} DOB model` : ""}`,
    xTitle: "",
    yTitle: "magnitude [dB]",
    traces,
    layout: {
      hovermode: "closest",
      xaxis: { type: "log", title: { text: "" }, anchor: "y", showticklabels: false, matches: "x2" },
      yaxis: { domain: [0.54, 1], title: { text: "|L| [dB]", standoff: 4 } },
      xaxis2: { type: "log", anchor: "y2", title: { text: "frequency [Hz]", standoff: 4 } },
      // the delay's phase runs off at high frequency; −540 deg keeps the crossover region readable
      yaxis2: {
        domain: [0, 0.44],
        anchor: "x2",
        title: { text: "phase of L [deg]", standoff: 4 },
        dtick: 90,
        ...(Number.isFinite(lo) ? { range: [Math.max(lo, -540) - 15, Math.min(hi, 180) + 15] } : {}),
      },
      shapes: [hline("y", 0, "0 dB"), hline("y2", -180, "-180 deg")],
      annotations: [
        {
          text: "0 dB",
          xref: "paper",
          x: 1,
          xanchor: "right",
          yref: "y",
          y: 0,
          yanchor: "bottom",
          showarrow: false,
          font: { size: 10, color: "#9aa7b6" },
        },
        {
          text: "−180 deg",
          xref: "paper",
          x: 1,
          xanchor: "right",
          yref: "y2",
          y: -180,
          yanchor: "bottom",
          showarrow: false,
          font: { size: 10, color: "#9aa7b6" },
        },
      ],
    },
  });
}

export function designTable(design, { id = "design-table" } = {}) {
  const g = (x) => x.gains || {};
  const loopCells = (l) => [
    l.ms === null ? flag("unstable", "bad") : { num: l.ms, d: 3 },
    { num: l.gain_margin, d: 2, title: l.gain_margin ? `${fmt(20 * Math.log10(l.gain_margin), 1)} dB` : undefined },
    { num: l.phase_margin_deg, d: 1 },
    { num: l.crossover_rad_s, d: 2 },
    l.stable ? flag("stable", "ok") : flag("unstable", "bad"),
  ];
  const bound = design.combined_ms_max;
  const rows = (design.points || []).map((p) => {
    const nmp = (p.ss_zeros || []).filter((z) => Math.hypot(z[0], z[1]) > 1).length;
    const stored = p.model_source === "stored models";
    const point = el(
      "span",
      {},
      stored
        ? el("span", {
            class: "stored-point",
            title: `stored models ${(p.model_ids || []).join(", ")}`,
            text: `${fmt(p.throttle_deg, 1)} deg · stored models`,
          })
        : `${fmt(p.throttle_deg, 1)} deg`,
      p.hand_edited
        ? el("span", {
            class: "flag warn hand-edited",
            text: "hand-edited",
            title: "gains set by hand (saved from the tuner), not tuned to the Ms bound",
          })
        : null,
    );
    const dobFlag =
      p.dob_stable === false
        ? flag("unstable", "bad")
        : p.dob_flagged
          ? flag(`Ms > ${fmt(bound, 1)}`, "warn")
          : p.dob_flagged === false
            ? flag("ok", "ok")
            : "—";
    return {
      attrs: {
        "data-point": p.throttle_deg,
        "data-source": stored ? "stored" : "identified",
        "data-gains": p.hand_edited ? "hand-edited" : "tuned",
      },
      cells: [
        point,
        { num: g(p).kp_deg_per_rpm, prec: 3 },
        { num: g(p).ki_deg_per_rpm_s, prec: 3 },
        { num: g(p).kd_deg_s_per_rpm, prec: 3 },
        ...loopCells(p.loop || {}),
        { num: p.ss_fit_percent_steps, d: 1 },
        nmp ? flag(`${nmp} NMP`, "warn") : flag("MP", "ok"),
        { num: p.ms_with_dob_single, d: 2, cls: p.ms_with_dob_single > bound ? "bad-num" : "" },
        { num: p.ms_with_dob_scheduled, d: 2, cls: p.ms_with_dob_scheduled > bound ? "bad-num" : "" },
        dobFlag,
        { num: p.matched_ms, d: 2, cls: "matched-ms" },
        { num: p.effective_damping_nms_per_rad, d: 3, cls: "damping" },
      ],
    };
  });
  const f = design.fixed_pid;
  if (f)
    rows.push({
      attrs: { class: "row-fixed", "data-point": "fixed" },
      cells: [
        `fixed PID (${fmt(f.throttle_deg, 1)} deg)`,
        { num: g(f).kp_deg_per_rpm, prec: 3 },
        { num: g(f).ki_deg_per_rpm_s, prec: 3 },
        { num: g(f).kd_deg_s_per_rpm, prec: 3 },
        ...loopCells(f.loop || {}),
        "—",
        "—",
        "—",
        "—",
        "—",
        "—",
        "—",
      ],
    });
  return tbl(
    [
      "Scheduling point",
      "Kp [deg/rpm]",
      "Ki [deg/(rpm·s)]",
      "Kd [deg·s/rpm]",
      "Ms [-]",
      "Gain margin [-]",
      "Phase margin [deg]",
      "Crossover [rad/s]",
      "Loop",
      "SS fit steps [%]",
      "SS zeros",
      "Ms with DOB, single model [-]",
      "Ms with DOB, scheduled [-]",
      "PID + DOB loop",
      "Ms, GS PID at the DOB's Ms [-]",
      "Effective damping [Nm·s/rad]",
    ],
    rows,
    { id, cls: "design" },
  );
}

/** The combined-loop checks above their bound (or unstable), at and between the scheduling points. */
function flaggedList(design, id) {
  const f = design.flagged || [];
  return f.length
    ? el(
        "div",
        { class: "notice flagged", id },
        el("strong", { text: `Loops above their bound or unstable (${f.length}):` }),
        el(
          "ul",
          { class: "small" },
          f.map((t) => el("li", { text: t })),
        ),
      )
    : el("p", { class: "small", id, text: "Every checked loop is stable and within its bound." });
}

/** The headline of a study that succeeded with warnings (summary.warnings): first on the page, never only red text in a table. */
function warningsNotice(warnings, id) {
  const w = warnings || [];
  if (!w.length) return null;
  return el(
    "div",
    { class: "notice design-warnings", id, role: "alert" },
    el("strong", {
      text: `⚠ Succeeded with ${w.length} design warning${w.length > 1 ? "s" : ""}: the controller design exceeds its stated bound where it was checked.`,
    }),
    el(
      "ul",
      {},
      w.map((t) => el("li", { text: t })),
    ),
    el("p", {
      class: "small",
      text: "Every flagged loop is listed under Controller design below; the results are shown, but the design does not meet its own robustness bound there.",
    }),
  );
}

function designPanel(design, idp = "") {
  const dob = design.dob || {};
  const q = (dob.scheduled || dob.single || [])[0];
  const hasBode = (design.points || []).some((p) => p.loop_bode);
  return panel(
    "Controller design",
    designTable(design),
    hasBode ? el("div", { class: "chart tall", id: `${idp}loop-bode` }) : null,
    hasBode
      ? caption(
          "Open-loop frequency response L(jω) = C(jω)·P(jω) of the speed loop at each scheduling point, with the PID alone and with the disturbance observer (its equivalent controller). " +
            "Gain crossover where |L| meets 0 dB; the phase margin is the distance of the phase from −180 deg there " +
            "(phases are drawn shifted by whole turns so they lie between −360 and 0 deg at crossover; below −540 deg, where the input delay dominates, the axis is cut off).",
        )
      : null,
    caption(
      `Each PID is tuned on the SS model of its scheduling point for Ms ≤ ${fmt(design.ms_max, 2)} (sensitivity peak); gain margin hover shows dB. ` +
        `${q ? `DOB: Q filter order ${q.q_order}, cutoff ${fmt(q.q_cutoff_hz, 1)} Hz, delay ${fmt(1000 * q.delay_s, 0)} ms. ` : ""}` +
        `Ms with DOB above the stated bound ${fmt(design.combined_ms_max, 2)} (gain margin ≥ Ms/(Ms−1), phase margin ≥ 2·asin(1/(2Ms))) is highlighted. ` +
        "Every loop is also checked between the points: the interpolated controller at 25/50/75 % of each segment on both neighbouring models (a frozen-plant check), closed-loop poles of the sampled loop and Ms. " +
        `Effective damping = B − ∂T_engine/∂ω at fixed throttle, from the simulator's steady state (Table 3's shaft alone: 0.089 Nm·s/rad). Off-grid rule: ${design.off_grid_rule || "—"}.`,
    ),
    flaggedList(design, `${idp}flagged`),
  );
}

function metricsRows(metrics, paperRamp) {
  return Object.entries(metrics || {}).map(([c, m]) => {
    const ref = paperRamp?.[c];
    return {
      attrs: { "data-controller": c },
      cells: [
        el(
          "span",
          { class: "method-name" },
          el("span", { class: "swatch", style: `background:${CONTROLLER_COLORS[c]}` }),
          ` ${CONTROLLER_NAMES[c] || c}`,
          m.status && m.status !== "succeeded" ? flag(m.status, "bad") : null,
        ),
        msCell(m.ms, m.unstable_loops, "ms"),
        msCell(m.ms_between_points, m.unstable_loops_between_points, "ms-grid", 2.5),
        { num: m.max_deviation_rpm, d: 2, cls: "max-dev" },
        { num: m.rmse_rpm, d: 2, cls: "rmse" },
        m.recovered ? { num: m.recovery_time_s, d: 2 } : flag("not recovered", "bad"),
        { num: m.peak_throttle_deg, d: 2 },
        { num: m.max_throttle_rate_deg_per_s, sig: 3, cls: "throttle-rate" },
        { num: m.saturation_time_s, d: 3, cls: m.saturation_time_s > 0 ? "warn-num" : "" },
        ...(paperRamp !== undefined
          ? [
              { num: ref?.max_deviation_rpm ?? null, d: 0, cls: "paper" },
              { num: ref?.rmse_rpm ?? null, d: 2, cls: "paper" },
              ratioCell(m.max_deviation_rpm, ref?.max_deviation_rpm),
              ratioCell(m.rmse_rpm, ref?.rmse_rpm),
            ]
          : []),
      ],
    };
  });
}

const METRIC_HEADERS = [
  "Controller",
  "Ms at the points [-]",
  "Ms between points [-]",
  "Max deviation [rpm]",
  "RMSE [rpm]",
  "Recovery time [s]",
  "Peak throttle [deg]",
  "Peak throttle rate [deg/s]",
  "Saturation time [s]",
];
const PAPER_METRIC_HEADERS = ["Max deviation, paper [rpm]", "RMSE, paper [rpm]", "Max dev. ours / paper", "RMSE ours / paper"];

/** The robustness study (summary.robustness): one row per scenario, max deviation / RMSE per controller. */
function robustnessPanel(rob, id) {
  const kinds = rob.controllers || [];
  const rows = Object.entries(rob.scenarios || {}).map(([name, sc]) => ({
    attrs: { "data-scenario": name },
    cells: [
      sc.description,
      ...kinds.flatMap((k) => {
        const c = sc.controllers[k] || {};
        return [
          { num: c.max_deviation_rpm, d: 2, cls: c.status !== "succeeded" ? "bad-num" : "" },
          { num: c.rmse_rpm, d: 2 },
        ];
      }),
    ],
  }));
  const headers = [
    "Scenario",
    ...kinds.flatMap((k) => [`${CONTROLLER_SHORT[k] || k} max dev. [rpm]`, `${CONTROLLER_SHORT[k] || k} RMSE [rpm]`]),
  ];
  const ms = rob.controller_ms || {};
  const between = rob.controller_ms_between_points;
  const worst = (k) =>
    `${CONTROLLER_SHORT[k] || k} ${msText(ms[k] ?? null)}` + (between ? ` (between points ${msText(between[k] ?? null)})` : "");
  return panel(
    "Robustness: the nominal design on perturbed plants",
    tbl(headers, rows, { id, cls: "robustness" }),
    caption(
      `Each controller is designed once on the nominal plant and run ${fmt(rob.duration_s, 0)} s on the perturbed one (paper ramp 10 → 70 Nm unless stated; friction = shaft and engine friction together). ` +
        `RMSE is over these ${fmt(rob.duration_s, 0)} s runs, so it differs from the 30 s runs above on the same plant (RMSE depends on run length). ` +
        `Worst checked Ms at the scheduling points: ${kinds.map(worst).join(", ")}.`,
    ),
    ...(rob.notes || []).map((n) => el("p", { class: "small caption robustness-note", text: `Note: ${n}` })),
  );
}

function paperReferenceTable(paper) {
  const rows = [];
  for (const [ramp, per] of Object.entries(paper.cruise))
    for (const [c, e] of Object.entries(per)) {
      rows.push([
        ramp === "ramp_up" ? "Ramp up 10 → 70 Nm" : "Ramp down 70 → 10 Nm",
        CONTROLLER_NAMES[c],
        { num: e.max_deviation_rpm, d: 0 },
        { num: e.rmse_rpm, d: 2 },
      ]);
    }
  return tbl(["Load", "Controller", "Max deviation [rpm]", "RMSE [rpm]"], rows, { id: "paper-cruise-table" });
}

function sameLoad(a, b) {
  return (
    a &&
    b &&
    ["type", "start_nm", "end_nm", "start_s", "end_s"].every((k) => Number(a[k] ?? NaN) === Number(b[k] ?? NaN) || a[k] === b[k])
  );
}

async function cruisePlots(container, run, controllers, prefix, refRpm, band, idp, titleSuffix = "") {
  const kinds = ["speed_rpm", "throttle_command_deg", "load_torque_nm"];
  const boxes = kinds.map((k) => chart(`${idp}${k}`));
  container.append(el("div", { class: "plot-grid three" }, boxes));
  let sig;
  try {
    sig = await studySignals(
      run,
      controllers.flatMap((c) => kinds.map((k) => `${prefix}${c}__${k}`)),
    );
  } catch (e) {
    container.append(el("p", { class: "form-error", text: `Signals could not be loaded: ${e.message}` }));
    sig = { t: [], channels: {} };
  }
  const tr = (k, unit) =>
    controllers
      .filter((c) => sig.channels[`${prefix}${c}__${k}`])
      .map((c) => line(CONTROLLER_SHORT[c] || c, sig.t, sig.channels[`${prefix}${c}__${k}`], CONTROLLER_COLORS[c], { unit }));
  const t1 = sig.t.length ? sig.t[sig.t.length - 1] : 1;
  const ref = refRpm
    ? [
        line("reference", [0, t1], [refRpm, refRpm], "#9aa7b6", { unit: "rpm", line: { dash: "dash", width: 1 } }),
        ...(band
          ? [
              {
                ...line(`±${fmt(band, 0)} rpm recovery band`, [0, t1], [refRpm + band, refRpm + band], "#6b7889", {
                  unit: "rpm",
                  line: { dash: "dot", width: 1 },
                }),
                legendgroup: "band",
              },
              {
                ...line("band", [0, t1], [refRpm - band, refRpm - band], "#6b7889", {
                  unit: "rpm",
                  line: { dash: "dot", width: 1 },
                }),
                legendgroup: "band",
                showlegend: false,
              },
            ]
          : []),
      ]
    : [];
  await plotFigure(boxes[0], {
    title: `Engine speed${titleSuffix}`,
    xTitle: "time [s]",
    yTitle: "speed [rpm]",
    traces: [...ref, ...tr("speed_rpm", "rpm")],
  });
  await plotFigure(boxes[1], {
    title: `Throttle command${titleSuffix}`,
    xTitle: "time [s]",
    yTitle: "throttle [deg]",
    traces: tr("throttle_command_deg", "deg"),
  });
  await plotFigure(boxes[2], {
    title: `Dyno load torque${titleSuffix}`,
    xTitle: "time [s]",
    yTitle: "load torque [Nm]",
    traces: tr("load_torque_nm", "Nm"),
  });
}

async function renderCruise(root, run) {
  const s = run.summary || {};
  const cfg = run.config || {};
  // like for like only: the paper's ramp, and a run long enough to see the recovery after it (5 s)
  const matched = Object.entries(PAPER_RAMPS).find(([, l]) => sameLoad(cfg.load, l) && (cfg.duration_s ?? 30) >= l.end_s + 5);
  const paper = await paperFigures();
  const paperRamp = matched ? paper.cruise[matched[0]] : undefined;
  const controllers = Object.keys(s.metrics || {});
  const warned = warningsNotice(s.warnings, "cruise-warnings");
  if (warned) root.append(warned);
  root.append(
    el(
      "div",
      { class: "two-col wide-left", id: "cruise-tables" },
      panel(
        "Cruise metrics: ours",
        tbl(paperRamp ? [...METRIC_HEADERS, ...PAPER_METRIC_HEADERS] : METRIC_HEADERS, metricsRows(s.metrics, paperRamp), {
          id: "metrics-table",
          cls: "metrics",
        }),
        caption(
          `Max deviation and RMSE (Eq. 27) of the speed from ${fmt(s.speed_rpm, 0)} rpm over the run; recovery = end of the last excursion outside the ±${fmt(Object.values(s.metrics || {})[0]?.band_rpm, 0)} rpm band after the load stops changing (excursions and gaps shorter than ${fmt(1000 * (Object.values(s.metrics || {})[0]?.min_dwell_s ?? NaN), 0)} ms ignored); saturation = time at 0 or the throttle limit. ` +
            "Ms = the worst sensitivity peak of the controller's loop at the scheduling points, and between them (the interpolated controller on both neighbouring models; with the DOB: of the combined loop); \"GS PID at the DOB's Ms\" is the GS PID retuned alone to the DOB's combined Ms, the fair comparison." +
            (matched
              ? ` The load is the paper's ${matched[0].replace("_", " ")}: the paper's values (${PAPER_CITE}, Tables 8–9) and the ratios ours / paper are shown beside ours.`
              : " This load differs from the paper's ramps, so the paper's numbers (right) are for reference only."),
        ),
        matched ? notesList(s.comparison_notes, ["cruise", "rmse", "operating_point"], "cruise-notes") : null,
      ),
      panel(
        "The paper's Tables 8–9",
        paperReferenceTable(paper),
        caption(
          `${PAPER_CITE}, Tables 8–9: speed deviation under the 10 → 70 Nm and 70 → 10 Nm load ramps in 10 s at 2000 rpm (published values).`,
        ),
      ),
    ),
  );
  if (s.design) root.append(designPanel(s.design, "cruise-"));
  if (s.robustness) root.append(robustnessPanel(s.robustness, "cruise-robustness"));
  const plots = panel("Speed, throttle and load per controller");
  root.append(plots);
  await loadPlotly();
  const lb = document.getElementById("cruise-loop-bode");
  if (lb) await loopBodePlot(lb, s.design, cfg.dob?.model);
  await cruisePlots(plots, run, controllers, "", s.speed_rpm, cfg.band_rpm ?? 5, "plot-cruise-");
  if (s.design) await tunerPanel(root, run, s.design);
}

// ---- interactive tuner (Cruise page) --------------------------------------------------------
/** Gains saved from the tuner for the next cruise run: {speed_rpm, points: {throttle: gains}} in localStorage. */
export const SAVED_GAINS_KEY = "enginebench.cruiseGains";
export function savedGains() {
  try {
    return JSON.parse(localStorage.getItem(SAVED_GAINS_KEY) || "null");
  } catch {
    return null;
  }
}

/** The SS model id of each scheduling point of a finished cruise run (stored ones, or those the run identified). */
function pointModels(run, design) {
  const out = {};
  for (const p of design.points || []) {
    if (p.model_source === "stored models") out[p.throttle_deg] = (p.model_ids || [])[0];
    else out[p.throttle_deg] = (run.models || []).find((m) => (m.name || "").startsWith(`ss @ ${p.throttle_deg} deg`))?.id;
  }
  return out;
}

async function tunerPanel(root, run, design) {
  const ids = pointModels(run, design);
  const points = (design.points || []).filter((p) => ids[p.throttle_deg]);
  if (!points.length) return;
  const cfg = run.config || {};
  const sel = el(
    "select",
    { id: "tuner-point", "aria-label": "Scheduling point" },
    points.map((p) => el("option", { value: String(p.throttle_deg), text: `${fmt(p.throttle_deg, 1)} deg` })),
  );
  const slider = el("input", {
    type: "range",
    id: "tuner-ms",
    min: "1.1",
    max: "3",
    step: "0.05",
    value: String(design.ms_max ?? 1.5),
    "aria-label": "Ms target",
  });
  const msOut = el("output", { id: "tuner-ms-value", text: fmt(Number(slider.value), 2) });
  const out = el("div", { id: "tuner-tiles" });
  const status = el("p", { class: "muted small", id: "tuner-status" });
  const save = el("button", {
    class: "btn small",
    id: "tuner-save",
    type: "button",
    text: "Save these gains for the next cruise run",
  });
  const boxes = { ref: chart("tuner-reference"), load: chart("tuner-load"), bode: chart("tuner-bode") };
  root.append(
    panel(
      "Tuner: response time against robustness, per scheduling point",
      el(
        "div",
        { class: "board-tools" },
        el("label", {}, "Point ", sel),
        el("label", {}, "Ms target (← slower, more robust · faster, less robust →) ", slider, " ", msOut),
        save,
      ),
      out,
      status,
      el("div", { class: "plot-grid three" }, boxes.ref, boxes.load, boxes.bode),
      caption(
        "Computed on the point's identified SS model with its input delay, the shaft (Table 3) and the controllers' speed filter, sampled at the model's rate: " +
          "the PID is retuned for the largest integral gain under the Ms target (the design's rule). Reference step: proportional and integral on the error, derivative on the measurement. " +
          "Saved gains replace the tuned ones of their points in the next cruise run from this page, and the design table marks them as hand-edited.",
      ),
    ),
  );
  let seq = 0,
    last = null;
  const update = async () => {
    const mine = ++seq;
    msOut.textContent = fmt(Number(slider.value), 2);
    status.textContent = "tuning…";
    let r;
    try {
      r = await api.tune({
        model_id: ids[Number(sel.value)],
        ms_target: Number(slider.value),
        speed_filter_hz: cfg.speed_filter_hz ?? 40,
        derivative: cfg.derivative ?? true,
      });
    } catch (e) {
      if (mine === seq) status.textContent = `Tuning failed: ${e.message}`;
      return;
    }
    if (mine !== seq) return; // a newer slider position is on its way
    last = r;
    status.textContent = "";
    const l = r.loop;
    out.replaceChildren(
      tiles([
        ["Kp", Number(r.gains.kp_deg_per_rpm).toPrecision(3), "deg/rpm"],
        ["Ki", Number(r.gains.ki_deg_per_rpm_s).toPrecision(3), "deg/(rpm·s)"],
        ["Kd", Number(r.gains.kd_deg_s_per_rpm).toPrecision(3), "deg·s/rpm"],
        ["Ms", l.ms === null ? "unbounded" : fmt(l.ms, 3), l.stable ? "stable" : "UNSTABLE"],
        ["Gain margin", fmt(l.gain_margin, 2), `${fmt(20 * Math.log10(l.gain_margin), 1)} dB`],
        ["Phase margin", fmt(l.phase_margin_deg, 1), "deg"],
        ["Crossover", fmt(l.crossover_rad_s, 2), "rad/s"],
      ]),
    );
    await plotFigure(boxes.ref, {
      title: "Reference step (1 rpm)",
      xTitle: "time [s]",
      yTitle: "speed change [rpm]",
      traces: [
        line("speed", r.time_s, r.reference_speed_rpm, "#4cc9f0", { unit: "rpm" }),
        line("reference", [0, r.time_s.at(-1)], [1, 1], "#9aa7b6", { unit: "rpm", line: { dash: "dash", width: 1 } }),
      ],
    });
    await plotFigure(boxes.load, {
      title: `Load step (${fmt(r.load_step_nm, 0)} Nm)`,
      xTitle: "time [s]",
      yTitle: "speed deviation [rpm]",
      traces: [
        line("speed deviation", r.time_s, r.load_speed_rpm, "#f25f5c", { unit: "rpm" }),
        { ...line("throttle", r.time_s, r.load_throttle_deg, "#f9a03f", { unit: "deg" }), yaxis: "y2" },
      ],
      layout: {
        yaxis: { zeroline: true, zerolinecolor: "#9aa7b6" },
        yaxis2: {
          overlaying: "y",
          side: "right",
          title: { text: "throttle change [deg]" },
          rangemode: "tozero",
          tickmode: "auto", // its own round ticks, not the left axis's gridlines (0.2, 1.01, 1.82, ...)
          nticks: 6,
          tickformat: ".2~f",
          showgrid: false,
        },
      },
    });
    await plotFigure(boxes.bode, {
      title: "Loop L = C·P (Bode)",
      xTitle: "",
      yTitle: "|L| [dB]",
      traces: [
        { ...line("|L|", r.frequency_hz, r.loop_magnitude_db, "#4cc9f0", { unit: "dB" }) },
        { ...line("phase of L", r.frequency_hz, r.loop_phase_deg, "#b388eb", { unit: "deg" }), xaxis: "x2", yaxis: "y2" },
      ],
      layout: {
        xaxis: { type: "log", anchor: "y", showticklabels: false, matches: "x2" },
        yaxis: { domain: [0.54, 1], title: { text: "|L| [dB]" } },
        xaxis2: { type: "log", anchor: "y2", title: { text: "frequency [Hz]" } },
        yaxis2: { domain: [0, 0.44], anchor: "x2", title: { text: "phase [deg]" }, dtick: 90, ...phaseRange(r.loop_phase_deg) },
        shapes: [hline("y", 0, "0 dB"), hline("y2", -180, "-180 deg")],
      },
    });
    if (window.studyView) window.studyView.tuned = (window.studyView.tuned || 0) + 1;
  };
  let timer = null;
  slider.addEventListener("input", () => {
    msOut.textContent = fmt(Number(slider.value), 2);
    clearTimeout(timer);
    timer = setTimeout(update, 150);
  });
  sel.addEventListener("change", update);
  save.addEventListener("click", () => {
    if (!last) return;
    const prev = savedGains();
    const keep = prev && prev.speed_rpm === run.summary?.speed_rpm ? prev.points : {};
    localStorage.setItem(
      SAVED_GAINS_KEY,
      JSON.stringify({ speed_rpm: run.summary?.speed_rpm, points: { ...keep, [sel.value]: last.gains } }),
    );
    status.textContent = `Saved the ${sel.value} deg gains (Ms ${msText(last.loop.ms)}): the next cruise run from this page uses them.`;
  });
  await update();
}

// ---- paper ------------------------------------------------------------------------------
async function renderPaper(root, run) {
  const s = run.summary || {};
  const meta = await paperFigures();
  const p = s.paper || meta;
  const tm = s.timings_s || {};
  const op = s.operating_point || {};
  const damp = (s.design?.points || []).map((q) => q.effective_damping_nms_per_rad).filter(Number.isFinite);
  const warned = warningsNotice(s.warnings, "paper-warnings");
  if (warned) root.append(warned);
  root.append(
    panel(
      "Run",
      tiles([
        [
          "Operating point",
          `${fmt(op.speed_rpm ?? 2000, 0)} rpm`,
          `identification and validation at ${fmt(op.identification_throttle_deg ?? 5, 0)} deg`,
        ],
        ["Elapsed", fmt(s.elapsed_s, 2), "s"],
        ["Identification", fmt(tm.identification, 2), "s"],
        ["Validation", fmt(tm.validation, 2), "s"],
        ["Cruise design", fmt(tm.cruise_design, 2), "s"],
        ["Cruise runs", fmt(tm.cruise_runs, 2), "s"],
        ["Robustness", fmt(tm.robustness, 2), "s"],
        [
          "Effective damping",
          damp.length ? `${fmt(Math.min(...damp), 2)}–${fmt(Math.max(...damp), 2)}` : "—",
          "Nm·s/rad (paper's shaft: 0.089)",
        ],
      ]),
      notesList(s.comparison_notes, ["operating_point"], "paper-op-note"),
    ),
  );
  const idRows = Object.entries(s.identification || {}).map(([m, e]) => ({
    attrs: { "data-method": m },
    cells: [
      el(
        "span",
        { class: "method-name" },
        el("span", { class: "swatch", style: `background:${METHOD_COLORS[m]}` }),
        ` ${METHOD_NAMES[m] || m}`,
      ),
      { num: e.fit_percent, d: 2, cls: "ours" },
      { num: p.identification?.[m]?.fit_percent ?? null, d: 2, cls: "paper" },
      ratioCell(e.fit_percent, p.identification?.[m]?.fit_percent),
      { num: e.fit_percent_steps, d: 2 },
      { num: e.fit_percent_estimation, d: 2 },
    ],
  }));
  const crRows = [];
  for (const [ramp, per] of Object.entries(s.cruise || {}))
    for (const [c, e] of Object.entries(per)) {
      const ref = p.cruise?.[ramp]?.[c];
      crRows.push({
        attrs: { "data-ramp": ramp, "data-controller": c },
        cells: [
          ramp === "ramp_up" ? "Ramp up 10 → 70 Nm" : ramp === "ramp_down" ? "Ramp down 70 → 10 Nm" : ramp,
          el(
            "span",
            { class: "method-name" },
            el("span", { class: "swatch", style: `background:${CONTROLLER_COLORS[c]}` }),
            ` ${CONTROLLER_NAMES[c] || c}`,
          ),
          msCell(e.ms, e.unstable_loops, "ms"),
          msCell(e.ms_between_points, e.unstable_loops_between_points, "ms-grid", 2.5),
          { num: e.max_deviation_rpm, d: 2, cls: "ours" },
          { num: ref?.max_deviation_rpm ?? null, d: 0, cls: "paper" },
          ratioCell(e.max_deviation_rpm, ref?.max_deviation_rpm),
          { num: e.rmse_rpm, d: 2, cls: "ours" },
          { num: ref?.rmse_rpm ?? null, d: 2, cls: "paper" },
          ratioCell(e.rmse_rpm, ref?.rmse_rpm),
          e.recovered ? { num: e.recovery_time_s, d: 2 } : flag("not recovered", "bad"),
          { num: e.peak_throttle_deg, d: 2 },
        ],
      });
    }
  root.append(
    el(
      "div",
      { class: "two-col" },
      panel(
        "Identification fit % (held-out chirp): ours vs paper §4",
        tbl(["Model", "Ours [%]", "Paper [%]", "Ours / paper", "Ours, held-out steps [%]", "Ours, estimation [%]"], idRows, {
          id: "paper-ident-table",
        }),
        caption(`Paper: ${PAPER_CITE}, §4 (published fit %). TF is ours only (used for the DOB design).`),
      ),
      panel(
        "Closed-loop validation RMSE: ours vs paper Tables 5–7",
        rmseTable(s.validation, p.validation, { id: "paper-rmse-table", tables: p.validation_tables ?? meta.validation_tables }),
        caption(
          `Paper: ${PAPER_CITE}, Tables 5–7 (ratio only where the paper's test is ours: Table 5's full-range sequence is the paper's own, unpublished). Torque PI ${s.validation_pi?.source === "tuned" ? `tuned on the SS model to Ms ${fmt(s.validation_pi?.ms, 2)} (bound ${fmt(s.validation_pi?.ms_max, 2)})` : "hand-set"}: Kp ${fmt(s.validation_pi?.kp_deg_per_nm, 4)} deg/Nm, Ki ${fmt(s.validation_pi?.ki_deg_per_nm_s, 3)} deg/(Nm·s).`,
        ),
        notesList(s.comparison_notes, ["validation", "validation_rmse"], "paper-validation-notes"),
      ),
    ),
  );
  root.append(
    panel(
      "Cruise control: ours vs paper Tables 8–9",
      tbl(
        [
          "Load",
          "Controller",
          "Ms at the points [-]",
          "Ms between points [-]",
          "Max dev. ours [rpm]",
          "Max dev. paper [rpm]",
          "Max dev. ours / paper",
          "RMSE ours [rpm]",
          "RMSE paper [rpm]",
          "RMSE ours / paper",
          "Recovery [s]",
          "Peak throttle [deg]",
        ],
        crRows,
        { id: "paper-cruise-ours" },
      ),
      caption(
        `Paper: ${PAPER_CITE}, Tables 8–9 (gain-scheduled PID without / with DOB); "—" where the paper reports no value. Ms = the worst sensitivity peak of each controller's loop at the scheduling points and between them (combined loop for the DOB); "GS PID at the DOB's Ms" is the GS PID retuned alone to the DOB's combined Ms.`,
      ),
      notesList(s.comparison_notes, ["cruise", "rmse"], "paper-cruise-notes"),
    ),
  );
  if (s.design) root.append(designPanel(s.design, "paper-"));
  if (s.robustness) root.append(robustnessPanel(s.robustness, "paper-robustness"));
  await loadPlotly();
  const lb = document.getElementById("paper-loop-bode");
  if (lb) await loopBodePlot(lb, s.design, run.config?.dob?.model);
  const controllers = [...new Set(Object.values(s.cruise || {}).flatMap((per) => Object.keys(per)))];
  for (const ramp of Object.keys(s.cruise || {})) {
    const box = panel(
      `Cruise overlays: ${ramp === "ramp_up" ? "load ramp up 10 → 70 Nm" : ramp === "ramp_down" ? "load ramp down 70 → 10 Nm" : ramp}`,
    );
    root.append(box);
    await cruisePlots(
      box,
      run,
      controllers,
      `${ramp}__`,
      op.speed_rpm ?? 2000,
      5,
      `plot-${ramp}-`,
      ramp === "ramp_up" ? " — ramp up" : ramp === "ramp_down" ? " — ramp down" : "",
    );
  }
  if (s.identification_detail?.methods) {
    const det = s.identification_detail;
    const board = panel(
      `Identification model board (${fmt(op.identification_throttle_deg ?? 5, 0)} deg / ${fmt(op.speed_rpm ?? 2000, 0)} rpm)`,
      modelBoard(det, { id: "paper-board" }),
      el(
        "div",
        { class: "plot-grid" },
        Object.keys(det.held_out_traces || {}).map((k) => chart(`plot-paper-held-${k}`)),
      ),
    );
    root.append(board);
    for (const k of Object.keys(det.held_out_traces || {}))
      await heldOutPlot(document.getElementById(`plot-paper-held-${k}`), det, k);
    await modelAnalysis(root, det, "paper-");
  }
}

const RENDERERS = {
  identification: renderIdentification,
  validation: renderValidation,
  cruise: renderCruise,
  paper: renderPaper,
};

/** Render the result panels of a finished study run into `root`; sets window.studyView for tests. */
export async function renderStudy(root, run) {
  window.studyView = { id: run.id, kind: run.kind, rendered: false };
  root.replaceChildren();
  if (run.status !== "succeeded") {
    root.append(
      el(
        "div",
        { class: "panel" },
        el("p", {
          class: run.status === "failed" ? "form-error" : "muted",
          text: `The run ${run.status}${run.reason ? `: ${run.reason}` : "."} No results to show.`,
        }),
      ),
    );
    window.studyView.rendered = true;
    return;
  }
  await RENDERERS[run.kind](root, run);
  window.studyView.rendered = true;
  window.studyView.plots = root.querySelectorAll(".js-plotly-plot").length;
}
