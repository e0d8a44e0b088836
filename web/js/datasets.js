// Datasets page: upload a measurement, map its channels, choose ranges and preprocessing, identify
// several structures, compare them (order selection, Bode with confidence bands and the empirical
// FRF, validation traces) and export the models.
import { api, ApiError } from "./api.js";
import { chartBox, COLORS, plotFigure } from "./charts.js";
import { el, fmt, fmtDate, progressBar, table, toast } from "./ui.js";

const METHODS = [
  ["ss", "State space (N4SID + refinement)"],
  ["tf", "Transfer function (continuous)"],
  ["hw", "Hammerstein–Wiener"],
  ["narx", "Nonlinear ARX (wavelet)"],
];

/** window.datasetsView: test hooks (loaded, selected id, last run, plots drawn). */
const view = (window.datasetsView = { loaded: false, selected: null, runId: null, plots: [], done: false });

async function upload(form, errorBox) {
  errorBox.textContent = "";
  const data = new FormData(form);
  if (!data.get("file") || !data.get("file").name) {
    errorBox.textContent = "choose a file first";
    return null;
  }
  for (const k of ["units", "name", "time_column", "sample_time_s"]) if (!data.get(k)) data.delete(k);
  try {
    return await api.uploadDataset(data); // through api.js: the session's CSRF token goes with it
  } catch (e) {
    if (!(e instanceof ApiError)) throw e;
    errorBox.textContent = `${e.field ? e.field + ": " : ""}${e.message}`;
    return null;
  }
}

function select(name, options, value, label, help) {
  const s = el(
    "select",
    { name, id: `ds-${name}` },
    options.map(([v, t]) => el("option", { value: v, text: t, selected: v === value })),
  );
  return el(
    "label",
    { class: "field" },
    el("span", { class: "flabel", text: label }),
    s,
    help ? el("span", { class: "muted small", text: help }) : null,
  );
}

function number(name, label, value, unit, extra = {}) {
  return el(
    "label",
    { class: "field" },
    el("span", { class: "flabel", text: unit ? `${label} [${unit}]` : label }),
    el("input", { type: "number", name, id: `ds-${name}`, value: value ?? "", step: "any", ...extra }),
  );
}

const val = (root, name) => root.querySelector(`[name='${name}']`).value;
const num = (root, name) => {
  const v = val(root, name);
  return v === "" ? null : Number(v);
};

export async function renderDatasets(root) {
  const errorBox = el("div", { id: "ds-upload-error", class: "field-error", role: "alert" });
  const form = el(
    "form",
    { id: "ds-upload", class: "form-grid" },
    el(
      "label",
      { class: "field" },
      el("span", { class: "flabel", text: "File (.csv, .parquet, .mf4)" }),
      el("input", { type: "file", name: "file", id: "ds-file", accept: ".csv,.parquet,.mf4" }),
    ),
    el(
      "label",
      { class: "field" },
      el("span", { class: "flabel", text: "Name" }),
      el("input", { type: "text", name: "name", maxlength: 200 }),
    ),
    el(
      "label",
      { class: "field" },
      el("span", { class: "flabel", text: "Units (JSON, if the header has none)" }),
      el("input", { type: "text", name: "units", placeholder: '{"torque": "Nm"}' }),
    ),
    el(
      "label",
      { class: "field" },
      el("span", { class: "flabel", text: "Time column (default time_s)" }),
      el("input", { type: "text", name: "time_column" }),
    ),
  );
  const uploadBtn = el("button", { class: "btn primary", id: "ds-upload-btn", type: "button", text: "Upload" });
  const listBox = el("div", { id: "ds-list" });
  const detail = el("div", { id: "ds-detail" });
  root.append(
    el("div", { class: "page-head" }, el("h1", { text: "Datasets" })),
    el("p", {
      class: "intro",
      text: "Bring your own bench log: upload it, map its channels, choose estimation and validation ranges, identify several model structures and export them. Nothing changes the sample rate unless you ask for it.",
    }),
    el(
      "div",
      { class: "panel" },
      el("h2", { text: "Upload a measurement" }),
      form,
      el("div", { class: "btn-row" }, uploadBtn),
      errorBox,
    ),
    el("div", { class: "panel" }, el("h2", { text: "Stored datasets" }), listBox),
    detail,
  );

  async function refresh() {
    const list = await api.datasets();
    listBox.replaceChildren(
      list.items.length
        ? table(
            ["Name", "File", "Samples", "Rate", "Duration", "sha256", "Mapped", "Created"],
            list.items.map((d) => [
              el("a", {
                href: "#",
                class: "ds-open",
                dataset: { id: d.id },
                text: d.name || d.id.slice(0, 8),
                onclick: (e) => {
                  e.preventDefault();
                  open(d.id);
                },
              }),
              d.file_name,
              String(d.n_samples),
              `${fmt(d.sample_rate_hz, 1)} Hz`,
              `${fmt(d.duration_s, 2)} s`,
              el("code", { text: d.sha256.slice(0, 12) }),
              d.mapped ? "yes" : "no",
              fmtDate(d.created_at),
            ]),
          )
        : el("p", { class: "muted", text: "No datasets yet." }),
    );
    view.loaded = true;
  }

  uploadBtn.addEventListener("click", async () => {
    uploadBtn.disabled = true;
    try {
      const d = await upload(form, errorBox);
      if (d) {
        toast(`stored ${d.name} (${d.n_samples} samples)`, "ok");
        await refresh();
        await open(d.id);
      }
    } finally {
      uploadBtn.disabled = false;
    }
  });

  async function open(id) {
    const d = await api.getDataset(id);
    view.selected = null;
    const names = d.channels.map((c) => c.name).filter((n) => n !== "time_s");
    const opts = names.map((n) => [n, `${n} [${d.channels.find((c) => c.name === n).unit}]`]);
    const m = d.mapping || {};
    const guessIn = m.input || names.find((n) => /throttle|input|^u$/.test(n)) || names[0];
    const guessOut = m.output || names.find((n) => /torque|output|^y$/.test(n) && n !== guessIn) || names[1] || names[0];
    const t0 = 0,
      t1 = d.duration_s,
      split = +(t0 + 0.7 * (t1 - t0)).toFixed(3);
    const mapping = el(
      "div",
      { class: "form-grid", id: "ds-mapping" },
      select("input", opts, guessIn, "Input u"),
      select(
        "output_mode",
        [
          ["direct", "measured torque"],
          ["eq17", "Eq. 17 from speed + dyno torque"],
        ],
        m.output_mode || "direct",
        "Output from",
      ),
      select("output", opts, guessOut, "Output y (direct)"),
      select("speed", opts, m.speed || names.find((n) => /speed/.test(n)) || names[0], "Speed [rpm] (Eq. 17)"),
      select(
        "dyno_torque",
        opts,
        m.dyno_torque || names.find((n) => /dyno_torque/.test(n)) || names[0],
        "Dyno torque [Nm] (Eq. 17)",
      ),
      number("inertia_kgm2", "Shaft inertia J", (m.bench || {}).inertia_kgm2 ?? 0.155, "kg m²", { min: 0 }),
      number("friction_nms_per_rad", "Friction B", (m.bench || {}).friction_nms_per_rad ?? 0.089, "N m s/rad", { min: 0 }),
      number("filter_cutoff_hz", "G_filter cutoff", (m.bench || {}).filter_cutoff_hz ?? 15, "Hz", { min: 0 }),
    );
    const pre = el(
      "div",
      { class: "form-grid", id: "ds-pre" },
      number("est_start", "Estimation from", t0, "s", { min: 0 }),
      number("est_end", "Estimation to", split, "s", { min: 0 }),
      number("val_start", "Validation from", split, "s", { min: 0 }),
      number("val_end", "Validation to", +t1.toFixed(3), "s", { min: 0 }),
      select(
        "detrend",
        [
          ["mean", "remove means"],
          ["linear", "remove linear trends"],
          ["none", "none"],
        ],
        "mean",
        "Detrend",
      ),
      number("resample_to_hz", "Resample to (blank = native)", "", "Hz", { min: 0 }),
      select(
        "filter",
        [
          ["none", "none"],
          ["lowpass", "low pass"],
          ["bandpass", "band pass"],
        ],
        "none",
        "Filter",
      ),
      number("filter_low_hz", "Band-pass low edge", "", "Hz", { min: 0 }),
      number("filter_high_hz", "Filter cutoff / high edge", "", "Hz", { min: 0 }),
      number("ss_order", "SS order (blank = choose on validation)", "", "", { min: 1, max: 10, step: 1 }),
    );
    const methods = el(
      "div",
      { class: "btn-row", id: "ds-methods" },
      METHODS.map(([k, label]) =>
        el(
          "label",
          { class: "check" },
          el("input", { type: "checkbox", name: `m-${k}`, value: k, checked: k === "ss" || k === "tf" }),
          " ",
          label,
        ),
      ),
    );
    const runError = el("div", { id: "ds-run-error", class: "field-error", role: "alert" });
    const runBtn = el("button", { class: "btn primary", id: "ds-identify", type: "button", text: "Identify" });
    const bar = progressBar();
    bar.node.hidden = true;
    const preview = chartBox("tall");
    preview.id = "ds-preview-plot";
    const results = el("div", { id: "ds-results" });
    detail.replaceChildren(
      el(
        "div",
        { class: "panel" },
        el("h2", { text: `Dataset ${d.name}` }),
        el(
          "p",
          { class: "muted small" },
          `${d.file_name} · ${d.file_format} · ${d.size_bytes} bytes · sha256 `,
          el("code", { text: d.sha256 || "—" }),
          ` · ${d.n_samples} samples at ${fmt(d.sample_rate_hz, 3)} Hz`,
          d.source_run_id
            ? el("span", {}, " · from run ", el("a", { href: `#/runs/${d.source_run_id}`, text: d.source_run_id.slice(0, 8) }))
            : null,
        ),
        d.import_notes.length
          ? el(
              "ul",
              { id: "ds-notes" },
              d.import_notes.map((n) => el("li", { text: n })),
            )
          : null,
        table(
          ["Channel", "Unit"],
          d.channels.map((c) => [c.name, c.unit]),
        ),
        el(
          "div",
          { class: "btn-row" },
          "Export:",
          ["csv", "parquet", "mf4", "mat"].map((f) =>
            el("a", { class: "btn small", href: `/api/datasets/${id}/export.${f}`, text: f.toUpperCase() }),
          ),
        ),
      ),
      el("div", { class: "panel" }, el("h2", { text: "Channels and ranges" }), mapping, preview),
      el(
        "div",
        { class: "panel" },
        el("h2", { text: "Preprocessing and structures" }),
        pre,
        methods,
        el("div", { class: "btn-row" }, runBtn, bar.node),
        runError,
      ),
      results,
    );

    let sig = { t: [], channels: {}, units: {} };
    const drawPreview = () => {
      const u = val(mapping, "input"),
        y = val(mapping, "output_mode") === "direct" ? val(mapping, "output") : val(mapping, "speed");
      const band = (a, b, color) => ({
        type: "rect",
        xref: "x",
        yref: "paper",
        x0: a,
        x1: b,
        y0: 0,
        y1: 1,
        fillcolor: color,
        opacity: 0.12,
        line: { width: 0 },
      });
      return plotFigure(preview, {
        title: "Input and output with the estimation (blue) and validation (orange) ranges",
        xTitle: "time [s]",
        yTitle: `${u} [${sig.units[u] || "-"}]`,
        traces: [
          {
            x: sig.t,
            y: sig.channels[u],
            name: `${u} [${sig.units[u] || "-"}]`,
            mode: "lines",
            line: { width: 1, color: COLORS[0] },
          },
          {
            x: sig.t,
            y: sig.channels[y],
            name: `${y} [${sig.units[y] || "-"}]`,
            mode: "lines",
            yaxis: "y2",
            line: { width: 1, color: COLORS[1] },
          },
        ],
        layout: {
          yaxis2: { title: { text: `${y} [${sig.units[y] || "-"}]` }, overlaying: "y", side: "right" },
          shapes: [
            band(num(pre, "est_start"), num(pre, "est_end"), "#4cc9f0"),
            band(num(pre, "val_start"), num(pre, "val_end"), "#f9a03f"),
          ],
        },
      });
    };
    mapping.addEventListener("change", drawPreview);
    pre.addEventListener("change", drawPreview);

    runBtn.addEventListener("click", async () => {
      runError.textContent = "";
      const methodsSel = METHODS.map(([k]) => k).filter((k) => methods.querySelector(`[name='m-${k}']`).checked);
      const mode = val(mapping, "output_mode");
      const mappingDoc = {
        time: "time_s",
        input: val(mapping, "input"),
        output_mode: mode,
        ...(mode === "direct"
          ? { output: val(mapping, "output") }
          : {
              speed: val(mapping, "speed"),
              dyno_torque: val(mapping, "dyno_torque"),
              bench: {
                inertia_kgm2: num(mapping, "inertia_kgm2"),
                friction_nms_per_rad: num(mapping, "friction_nms_per_rad"),
                filter_cutoff_hz: num(mapping, "filter_cutoff_hz"),
              },
            }),
      };
      const filter = val(pre, "filter");
      const doc = {
        kind: "dataset_identification",
        dataset_id: id,
        label: `identify ${d.name}`,
        methods: methodsSel,
        mapping: mappingDoc,
        ss_order: num(pre, "ss_order"),
        preprocessing: {
          estimation_range: { start_s: num(pre, "est_start"), end_s: num(pre, "est_end") },
          validation_range: { start_s: num(pre, "val_start"), end_s: num(pre, "val_end") },
          detrend: val(pre, "detrend"),
          resample_to_hz: num(pre, "resample_to_hz"),
          filter:
            filter === "none"
              ? null
              : {
                  type: filter,
                  high_hz: num(pre, "filter_high_hz"),
                  ...(filter === "bandpass" ? { low_hz: num(pre, "filter_low_hz") } : {}),
                },
        },
      };
      runBtn.disabled = true;
      view.done = false;
      try {
        const created = await api.createRun(doc);
        view.runId = created.id;
        bar.node.hidden = false;
        let run;
        for (;;) {
          run = await api.getRun(created.id);
          bar.set(run.progress, run.progress_message || run.status);
          if (!["queued", "running"].includes(run.status)) break;
          await new Promise((r) => setTimeout(r, 300));
        }
        if (run.status !== "succeeded") {
          runError.textContent = `${run.status}: ${run.reason}`;
          return;
        }
        await showResults(results, run);
      } catch (e) {
        runError.textContent = e instanceof ApiError ? `${e.field ? e.field + ": " : ""}${e.message}` : String(e);
      } finally {
        runBtn.disabled = false;
      }
    });
    sig = await api.datasetSignals(id);
    await drawPreview();
    view.selected = id; // the page is ready for this dataset
  }

  await refresh();
}

async function showResults(root, run) {
  const s = run.summary;
  const modelIds = Object.fromEntries(run.models.map((m) => [m.method, m.id]));
  const rows = Object.entries(s.methods).map(([k, e]) => [
    k.toUpperCase(),
    e.order ?? "—",
    `${e.input_delay_samples ?? "—"} samples`,
    fmt(e.fit_percent_estimation, 2),
    el("b", { text: fmt(e.fit_percent_validation, 2) }),
    (e.warnings || []).join("; ") || "—",
    modelIds[k]
      ? el(
          "span",
          { class: "btn-row" },
          ["json", "mat", "py"]
            .filter((f) => f === "json" || k !== "narx")
            .map((f) =>
              el("a", {
                class: "btn small",
                href: `/api/models/${modelIds[k]}/export.${f}`,
                text: f === "py" ? "python-control" : f.toUpperCase(),
              }),
            ),
        )
      : "—",
  ]);
  const coeffRows = [];
  for (const [k, e] of Object.entries(s.methods)) {
    for (const p of (e.uncertainty || {}).parameters || [])
      coeffRows.push([k.toUpperCase(), p.name, p.value.toPrecision(6), `± ${p.std.toPrecision(3)}`]);
  }
  const orderBox = chartBox("square"),
    bodeBox = chartBox("tall"),
    cohBox = chartBox(),
    pzBox = chartBox("square"),
    valBox = chartBox("tall");
  root.replaceChildren(
    el(
      "div",
      { class: "panel", id: "ds-result-panel" },
      el("h2", { text: "Models" }),
      el("p", { class: "muted small", text: s.preprocessing.join(" → ") }),
      s.rate_change ? el("p", { class: "warn-text", id: "ds-rate-change", text: s.rate_change }) : null,
      el("p", {
        class: "muted small",
        text: `operating point u = ${fmt(s.operating_point.u, 3)} ${s.operating_point.u_unit}, y = ${fmt(s.operating_point.y, 3)} ${s.operating_point.y_unit}; input delay ${s.input_delay_samples} samples (${fmt(s.input_delay_s * 1000, 1)} ms, ${s.delay_source})`,
      }),
      table(["Method", "Order", "Delay", "Fit est. [%]", "Fit val. [%]", "Warnings", "Export"], rows, { cls: "ds-fit-table" }),
      coeffRows.length
        ? el(
            "details",
            { id: "ds-coefficients" },
            el("summary", { text: "Coefficients with one standard deviation" }),
            table(["Method", "Coefficient", "Value", "Std"], coeffRows),
          )
        : null,
    ),
    el("div", { class: "two-col" }, el("div", { class: "panel" }, orderBox), el("div", { class: "panel" }, pzBox)),
    el("div", { class: "panel" }, bodeBox, cohBox),
    el("div", { class: "panel" }, valBox),
  );
  view.plots = [];
  const sel = (s.order_selection || {}).ss;
  if (sel) {
    const orders = sel.scores.map((x) => x.order);
    await plotFigure(orderBox, {
      title: `SS order selection (suggested order ${sel.suggested_order})`,
      xTitle: "order n [-]",
      yTitle: "validation fit [%]",
      traces: [
        { x: orders, y: sel.scores.map((x) => x.fit_percent_validation), name: "validation fit [%]", mode: "lines+markers" },
        { x: orders, y: sel.scores.map((x) => x.aic), name: "AIC (estimation) [-]", mode: "lines+markers", yaxis: "y2" },
        {
          x: [sel.suggested_order],
          y: [sel.scores.find((x) => x.order === sel.suggested_order).fit_percent_validation],
          name: "suggested",
          mode: "markers",
          marker: { size: 13, symbol: "star", color: "#ffd166" },
        },
      ],
      layout: { yaxis2: { title: { text: "AIC [-]" }, overlaying: "y", side: "right" } },
    });
    orderBox.id = "ds-order-plot";
    view.plots.push("order");
  } else {
    orderBox.append(el("p", { class: "muted", text: "SS order was given; leave it blank to see the order selection." }));
  }
  // Bode: models with their 95 % bands, the empirical FRF, the excited band shaded
  const frf = s.empirical_frf;
  const traces = [];
  let i = 0;
  for (const [k, e] of Object.entries(s.methods)) {
    const c = COLORS[i++ % COLORS.length];
    if (!e.bode) continue;
    const b = e.bode_confidence;
    if (b) {
      traces.push({
        x: b.frequency_hz,
        y: b.magnitude_db_high,
        mode: "lines",
        line: { width: 0 },
        showlegend: false,
        hoverinfo: "skip",
        name: `${k} band`,
      });
      traces.push({
        x: b.frequency_hz,
        y: b.magnitude_db_low,
        mode: "lines",
        line: { width: 0 },
        fill: "tonexty",
        fillcolor: c + "40",
        name: `${k.toUpperCase()} ${Math.round(b.level * 100)} % band`,
        hoverinfo: "skip",
      });
    }
    traces.push({
      x: e.bode.frequency_hz,
      y: e.bode.magnitude_db,
      mode: "lines",
      name: `${k.toUpperCase()} model [dB]`,
      line: { color: c, width: 1.6 },
    });
  }
  traces.push({
    x: frf.frequency_hz,
    y: frf.magnitude_db,
    mode: "markers",
    name: "empirical FRF (H1) [dB]",
    marker: { size: 3, color: "#c9d3df" },
  });
  const [fLo, fHi] = frf.excited_band_hz;
  await plotFigure(bodeBox, {
    title: "Bode magnitude: models with confidence bands, empirical FRF, excited band shaded",
    xTitle: "frequency [Hz]",
    yTitle: "magnitude [dB]",
    traces,
    layout: {
      xaxis: { type: "log" },
      hovermode: "closest",
      shapes: [
        {
          type: "rect",
          xref: "x",
          yref: "paper",
          x0: fLo,
          x1: fHi,
          y0: 0,
          y1: 1,
          fillcolor: "#7bd389",
          opacity: 0.08,
          line: { width: 0 },
        },
      ],
    },
  });
  bodeBox.id = "ds-bode-plot";
  await plotFigure(cohBox, {
    title: "Coherence of the measured input and output",
    xTitle: "frequency [Hz]",
    yTitle: "coherence [-]",
    traces: [{ x: frf.frequency_hz, y: frf.coherence, mode: "lines", name: "coherence [-]", line: { color: "#b388eb" } }],
    layout: {
      xaxis: { type: "log" },
      yaxis: { range: [0, 1.05] },
      shapes: [
        {
          type: "rect",
          xref: "x",
          yref: "paper",
          x0: fLo,
          x1: fHi,
          y0: 0,
          y1: 1,
          fillcolor: "#7bd389",
          opacity: 0.08,
          line: { width: 0 },
        },
      ],
    },
  });
  cohBox.id = "ds-coherence-plot";
  view.plots.push("bode", "coherence");
  // pole-zero map (discrete models: z-plane) with the pole clouds of the parameter draws
  const pz = [];
  i = 0;
  for (const [k, e] of Object.entries(s.methods)) {
    const c = COLORS[i++ % COLORS.length];
    if (!e.poles || k === "tf") continue;
    const cloud = (e.bode_confidence || {}).pole_draws || [];
    if (cloud.length)
      pz.push({
        x: cloud.map((p) => p[0]),
        y: cloud.map((p) => p[1]),
        mode: "markers",
        name: `${k.toUpperCase()} pole region (draws)`,
        marker: { size: 3, color: c, opacity: 0.25 },
      });
    pz.push({
      x: e.poles.map((p) => p[0]),
      y: e.poles.map((p) => p[1]),
      mode: "markers",
      name: `${k.toUpperCase()} poles`,
      marker: { symbol: "x", size: 10, color: c },
    });
    if (e.zeros && e.zeros.length)
      pz.push({
        x: e.zeros.map((p) => p[0]),
        y: e.zeros.map((p) => p[1]),
        mode: "markers",
        name: `${k.toUpperCase()} zeros`,
        marker: { symbol: "circle-open", size: 10, color: c },
      });
  }
  const th = Array.from({ length: 101 }, (_, k) => (2 * Math.PI * k) / 100);
  pz.push({ x: th.map(Math.cos), y: th.map(Math.sin), mode: "lines", name: "unit circle", line: { color: "#394555", width: 1 } });
  await plotFigure(pzBox, {
    title: "Pole-zero map (z-plane) with pole regions",
    xTitle: "real [-]",
    yTitle: "imaginary [-]",
    traces: pz,
    layout: { hovermode: "closest", yaxis: { scaleanchor: "x" } },
  });
  const sig = await api.signals(run.id, { maxPoints: 3000 });
  const simTraces = Object.keys(sig.channels)
    .filter((c) => c.endsWith("_simulated"))
    .map((c, k) => ({
      x: sig.t,
      y: sig.channels[c],
      name: `${c.replace("_simulated", "").toUpperCase()} simulated [${s.operating_point.y_unit}]`,
      mode: "lines",
      line: { width: 1.2, color: COLORS[k % COLORS.length] },
    }));
  await plotFigure(valBox, {
    title: "Validation range: measured output and free-run simulations",
    xTitle: "time [s]",
    yTitle: `output [${s.operating_point.y_unit}]`,
    traces: [
      {
        x: sig.t,
        y: sig.channels.measured,
        name: `measured [${s.operating_point.y_unit}]`,
        mode: "lines",
        line: { width: 1, color: "#c9d3df" },
      },
      ...simTraces,
    ],
  });
  view.plots.push("validation");
  view.done = true;
}
