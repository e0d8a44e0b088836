// Sweep page: build a sweep from any stored run (#/sweep?from=<id>), watch its members finish and
// see the results (#/sweep/<id>): member table, metric against one varied field, heat map over two,
// histogram for Monte Carlo. Members with their own run open it on click.
import { api } from "./api.js";
import { el, fmt, humanize, progressBar, statusBadge, table, toast } from "./ui.js";
import { chartBox, plotFigure } from "./charts.js";

const SUGGESTED = [
  ["plant.shaft.inertia_kgm2", "shaft inertia [kg m²]"],
  ["plant.shaft.friction_nms_per_rad", "shaft friction [N m s/rad]"],
  ["plant.engine.induction_to_power_deg", "induction-to-power delay [deg crank]"],
  ["noise.speed_noise_rpm", "encoder noise [rpm]"],
  ["dyno.setpoint_rpm", "speed set-point [rpm] (bench)"],
  ["throttle.amplitude_deg", "throttle amplitude [deg] (bench chirp)"],
  ["throttle.value_deg", "throttle [deg] (bench constant)"],
  ["dob.q_cutoff_hz", "Q-filter cutoff [Hz] (cruise)"],
  ["ms_max", "Ms bound (cruise)"],
  ["seed", "seed"],
];
const ACTIVE = new Set(["queued", "running"]);

/** Unit of a dotted field or metric name, from its suffix (the project's naming rule). */
function unitOf(name) {
  const m = /_(rpm|deg|nm|kgm2|hz|s|nms_per_rad|pct|percent)$/.exec(name || "");
  return m ? { kgm2: "kg m²", nm: "N m", hz: "Hz", nms_per_rad: "N m s/rad", pct: "%", percent: "%" }[m[1]] || m[1] : "-";
}
const label = (name) => `${name} [${unitOf(name)}]`;

export async function renderSweep(root, id, query) {
  return id ? renderResults(root, id) : renderBuilder(root, query.get("from"));
}

// ---- builder ------------------------------------------------------------------------
async function renderBuilder(root, fromId) {
  const runs = (await api.listRuns({ limit: 100 })).items.filter((r) => !["live", "sweep", "paper"].includes(r.kind));
  const pick = el(
    "select",
    { id: "sweep-base", "aria-label": "base run" },
    runs.map((r) =>
      el("option", { value: r.id, text: `${r.kind} · ${r.label || r.id.slice(0, 8)} · ${r.status}`, selected: r.id === fromId }),
    ),
  );
  if (!runs.length)
    pick.append(el("option", { value: "", text: "no stored bench, identification, validation or cruise run yet" }));
  const mode = el(
    "select",
    { id: "sweep-mode", "aria-label": "design" },
    el("option", { value: "grid", text: "grid (lists of values)" }),
    el("option", { value: "monte_carlo", text: "Monte Carlo (distributions)" }),
  );
  const rowsBox = el("div", { class: "sweep-rows" });
  const samples = el("input", { id: "sweep-samples", type: "number", min: 1, max: 10000, value: 50, "aria-label": "samples" });
  const seed = el("input", { id: "sweep-seed", type: "number", min: 0, value: 0, "aria-label": "seed" });
  const keep = el("input", { id: "sweep-keep", type: "checkbox" });
  const name = el("input", { id: "sweep-label", type: "text", maxlength: 200, placeholder: "label" });
  const err = el("p", { class: "form-error", role: "alert" });
  const datalist = el(
    "datalist",
    { id: "sweep-paths" },
    SUGGESTED.map(([v, t]) => el("option", { value: v, label: t })),
  );

  const addRow = (path = "plant.shaft.inertia_kgm2", values = "0.1, 0.155, 0.2") => {
    const row = el(
      "div",
      { class: "sweep-row" },
      el("input", { class: "sw-path", type: "text", list: "sweep-paths", value: path, "aria-label": "field", size: 34 }),
      el("input", {
        class: "sw-values grid-only",
        type: "text",
        value: values,
        "aria-label": "values",
        title: "comma-separated values",
        size: 24,
      }),
      el(
        "select",
        { class: "sw-dist mc-only", "aria-label": "distribution" },
        el("option", { value: "uniform", text: "uniform low–high" }),
        el("option", { value: "normal", text: "normal mean ± std" }),
      ),
      el("input", { class: "sw-a mc-only", type: "number", step: "any", value: 0.12, "aria-label": "low or mean", size: 8 }),
      el("input", { class: "sw-b mc-only", type: "number", step: "any", value: 0.19, "aria-label": "high or std", size: 8 }),
      el("button", { type: "button", class: "btn small", text: "remove", onclick: () => row.remove() }),
    );
    rowsBox.append(row);
    sync();
  };
  const sync = () => {
    const mc = mode.value === "monte_carlo";
    root.querySelectorAll(".grid-only").forEach((n) => {
      n.hidden = mc;
    });
    root.querySelectorAll(".mc-only").forEach((n) => {
      n.hidden = !mc;
    });
  };
  mode.addEventListener("change", sync);

  const submit = async (ev) => {
    ev.preventDefault();
    err.textContent = "";
    try {
      const base = await api.getRun(pick.value);
      const config = { ...base.config };
      delete config.models; // re-embedded by the server from model_ids only at the top level
      const doc = { kind: "sweep", label: name.value, seed: Number(seed.value) || 0, base: config, keep_signals: keep.checked };
      const rows = [...rowsBox.querySelectorAll(".sweep-row")];
      if (mode.value === "grid") {
        doc.grid = Object.fromEntries(
          rows.map((r) => [
            r.querySelector(".sw-path").value.trim(),
            r
              .querySelector(".sw-values")
              .value.split(",")
              .map((v) => v.trim())
              .filter(Boolean)
              .map(Number),
          ]),
        );
      } else {
        doc.monte_carlo = {
          samples: Number(samples.value),
          distributions: Object.fromEntries(
            rows.map((r) => {
              const a = Number(r.querySelector(".sw-a").value),
                b = Number(r.querySelector(".sw-b").value);
              const d =
                r.querySelector(".sw-dist").value === "uniform"
                  ? { type: "uniform", low: a, high: b }
                  : { type: "normal", mean: a, std: b };
              return [r.querySelector(".sw-path").value.trim(), d];
            }),
          ),
        };
      }
      const created = await api.createRun(doc);
      location.hash = `#/sweep/${created.id}`;
    } catch (e) {
      err.textContent = humanize(e);
    }
  };

  root.append(
    el(
      "div",
      { class: "panel" },
      el("h2", { text: "New sweep" }),
      el("p", {
        class: "muted",
        text:
          "Run a stored run again once per member, with some of its fields varied: a grid of values, or Monte Carlo draws. " +
          "A cruise sweep designs the controllers once on the base run's plant and runs them against each member's plant.",
      }),
      el(
        "form",
        { class: "sweep-form", onsubmit: submit },
        el("label", {}, "Base run ", pick),
        datalist,
        el("label", {}, "Design ", mode),
        el("label", { class: "mc-only" }, "Samples ", samples),
        el("label", {}, "Seed ", seed),
        el("label", {}, keep, " keep every member's signals (each becomes a run of its own)"),
        el("label", {}, "Label ", name),
        el("h3", { text: "Varied fields" }),
        rowsBox,
        el("button", {
          type: "button",
          class: "btn small",
          text: "add field",
          onclick: () => addRow("throttle.value_deg", "3, 5, 8"),
        }),
        err,
        el("button", { type: "submit", class: "btn primary", id: "sweep-start", text: "Start sweep" }),
      ),
    ),
  );
  addRow();
  return null;
}

// ---- results ------------------------------------------------------------------------
async function renderResults(root, id) {
  const bar = progressBar();
  const head = el("div", { class: "sweep-head" });
  const metricPick = el("select", { id: "sweep-metric", "aria-label": "metric" });
  const plots = el("div", { class: "sweep-plots" });
  const main = chartBox("sweep-main");
  const second = chartBox("sweep-second");
  plots.append(main, second);
  const tableBox = el("div", { class: "sweep-table" });
  const cancel = el("button", {
    class: "btn danger",
    id: "sweep-cancel",
    text: "Cancel sweep",
    onclick: async () => {
      try {
        await api.cancelRun(id);
        toast("cancelling the sweep");
      } catch (e) {
        toast(humanize(e), "error");
      }
    },
  });
  root.append(
    el("div", { class: "panel" }, head, bar.node, el("div", { class: "row" }, el("label", {}, "Metric ", metricPick), cancel)),
    el("div", { class: "panel" }, plots),
    el("div", { class: "panel" }, el("h3", { text: "Members" }), tableBox),
  );

  let timer = null;
  let stopped = false;
  let lastKey = "";
  let userPicked = false; // until the user picks a metric, the default follows the members in
  const refresh = async () => {
    const [run, page] = await Promise.all([
      api.getRun(id),
      fetch(`/api/runs/${encodeURIComponent(id)}/members?limit=10000`).then((r) => r.json()),
    ]);
    const members = page.items;
    const done = members.filter((m) => m.status !== "queued").length;
    bar.set(members.length ? done / members.length : run.progress, `${done} of ${members.length} members · ${run.status}`);
    const fields = Object.keys(members[0]?.inputs || {});
    const metrics = [...new Set(members.flatMap((m) => Object.keys(m.metrics)))].sort();
    if (metricPick.options.length !== metrics.length || !userPicked) {
      const keep = userPicked ? metricPick.value : "";
      metricPick.replaceChildren(...metrics.map((m) => el("option", { value: m, text: m })));
      const varies = (name) =>
        new Set(members.filter((m) => name in m.metrics).map((m) => m.metrics[name].toPrecision(6))).size > 1;
      const preferred =
        metrics.find((m) => /max_deviation_rpm$/.test(m)) ||
        metrics.find((m) => /rmse_rpm$/.test(m)) ||
        metrics.find(varies) ||
        metrics[0];
      metricPick.value = metrics.includes(keep) ? keep : preferred || "";
    }
    head.replaceChildren(
      el("h2", {}, `Sweep ${run.label || id.slice(0, 8)} `, statusBadge(run.status)),
      el("p", {
        class: "muted",
        text:
          `base ${run.config.base.kind} · ${run.config.grid && Object.keys(run.config.grid).length ? "grid" : "Monte Carlo"} over ` +
          `${fields.join(", ")}${run.summary.executor ? ` · ran on ${run.summary.executor}` : ""}${run.reason ? ` · ${run.reason}` : ""}`,
      }),
    );
    cancel.hidden = !ACTIVE.has(run.status);
    const key = `${done}|${metricPick.value}|${run.status}`;
    if (key !== lastKey) {
      lastKey = key;
      drawTable(tableBox, members, fields, metricPick.value);
      await drawPlots(main, second, run, members, fields, metricPick.value);
    }
    if (!stopped && ACTIVE.has(run.status)) timer = setTimeout(() => refresh().catch((e) => toast(humanize(e), "error")), 1000);
  };
  metricPick.addEventListener("change", () => {
    userPicked = true;
    lastKey = "";
    clearTimeout(timer);
    refresh();
  });
  await refresh();
  return () => {
    stopped = true;
    clearTimeout(timer);
  };
}

function drawTable(box, members, fields, metric) {
  const rows = members.map((m) => [
    m.run_id ? el("a", { href: `#/runs/${m.run_id}`, text: `#${m.index}` }) : `#${m.index}`,
    ...fields.map((f) => fmt(m.inputs[f], 4)),
    statusBadge(m.status),
    fmt(m.metrics[metric], 3),
    fmt(m.wall_s, 2),
  ]);
  box.replaceChildren(table(["member", ...fields.map(label), "status", label(metric), "wall [s]"], rows, { cls: "members" }));
}

async function drawPlots(main, second, run, members, fields, metric) {
  const ok = members.filter((m) => metric in m.metrics);
  const y = ok.map((m) => m.metrics[metric]);
  const open = (pts) => {
    const m = pts.points?.[0]?.customdata;
    if (m) location.hash = `#/runs/${m}`;
  };
  const isGrid = !!(run.config.grid && Object.keys(run.config.grid).length);
  if (isGrid && fields.length === 2) {
    const xs = run.config.grid[fields[0]],
      ys = run.config.grid[fields[1]];
    const z = ys.map((b) =>
      xs.map((a) => ok.find((m) => m.inputs[fields[0]] === a && m.inputs[fields[1]] === b)?.metrics[metric] ?? null),
    );
    await plotFigure(main, {
      title: `${metric} over ${fields[0]} and ${fields[1]}`,
      xTitle: label(fields[0]),
      yTitle: label(fields[1]),
      traces: [
        {
          type: "heatmap",
          x: xs.map(String),
          y: ys.map(String),
          z,
          name: metric,
          colorbar: { title: { text: label(metric) } },
          showlegend: true,
        },
      ],
    });
  } else {
    await plotFigure(main, {
      title: `${metric} against ${fields[0]}`,
      xTitle: label(fields[0]),
      yTitle: label(metric),
      traces: [
        {
          type: "scatter",
          mode: "markers",
          name: "members",
          x: ok.map((m) => m.inputs[fields[0]]),
          y,
          customdata: ok.map((m) => m.run_id),
          text: ok.map((m) => `member #${m.index}`),
          marker: { size: 7 },
        },
      ],
    });
  }
  main.on?.("plotly_click", open);
  if (!isGrid) {
    await plotFigure(second, {
      title: `Distribution of ${metric} over ${ok.length} members`,
      xTitle: label(metric),
      yTitle: "members [-]",
      traces: [{ type: "histogram", x: y, name: metric, nbinsx: Math.min(40, Math.max(5, Math.round(Math.sqrt(y.length)))) }],
    });
  } else if (fields.length >= 2) {
    await plotFigure(second, {
      title: `${metric} against ${fields[0]}, one line per ${fields[1]}`,
      xTitle: label(fields[0]),
      yTitle: label(metric),
      traces: run.config.grid[fields[1]].map((b) => {
        const line = ok.filter((m) => m.inputs[fields[1]] === b);
        return {
          type: "scatter",
          mode: "lines+markers",
          name: `${fields[1]} = ${b}`,
          x: line.map((m) => m.inputs[fields[0]]),
          y: line.map((m) => m.metrics[metric]),
          customdata: line.map((m) => m.run_id),
        };
      }),
    });
    second.on?.("plotly_click", open);
  } else {
    second.hidden = true;
  }
}
