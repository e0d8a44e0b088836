// Sequence editor: a table of steps (add, remove, reorder, edit with validation per cell), saved
// sequences in this browser, a preview of the set-point profile, and Run live / Run as batch.
import { api } from "./api.js";
import { el, fmt, humanize, toast } from "./ui.js";
import { loadPlotly } from "./charts.js";
import { fieldBounds, runSchemas } from "./schema.js";
import { held } from "./session.js";

const STORE = "enginebench.sequences";
/** Columns: key, header, unit, and the field's path in the SequenceStep schema (which gives its bounds). */
const COLS = [
  ["setpoint_rpm", "Speed setpoint", "rpm", "setpoint_rpm"],
  ["load_torque_nm", "Load", "Nm", "load_torque_nm"],
  ["engine_torque_nm", "Engine torque", "Nm", "engine_torque_nm"],
  ["throttle_deg", "Throttle", "deg", "throttle_deg"],
  ["speed_rpm_per_s", "Speed ramp", "rpm/s", "ramps.speed_rpm_per_s"],
  ["band_rpm", "Settle band ±", "rpm", "settle.band_rpm"],
  ["hold_s", "Settle hold", "s", "settle.hold_s"],
  ["timeout_s", "Settle timeout", "s", "settle.timeout_s"],
  ["dwell_s", "Dwell", "s", "dwell_s"],
  ["record_s", "Record last", "s", "record_s"],
];
/** What the page calls each engine mode (the modes themselves are the schema's enum). */
/** The bounds of every column and of the two mode selects, from the published step schema. */
async function stepBounds() {
  const defs = await runSchemas();
  const of = (path) => {
    const b = fieldBounds(defs, "SequenceStep", path);
    if (!b) throw new Error(`the server's SequenceStep schema has no field ${path}`);
    return b;
  };
  return {
    cols: Object.fromEntries(COLS.map(([key, , , path]) => [key, of(path)])),
    dynoModes: of("dyno_mode").enum,
    engineModes: of("engine_mode").enum,
  };
}

/** "must be between 0 and 8000 rpm", or with "above"/"below" for an exclusive bound. */
function rangeText({ min, max, minExclusive, maxExclusive }, unit) {
  if (!minExclusive && !maxExclusive) return `must be between ${min} and ${max} ${unit}`;
  return `must be ${minExclusive ? "above" : "at least"} ${min} and ${maxExclusive ? "below" : "at most"} ${max} ${unit}`;
}

function outOfRange({ min = -Infinity, max = Infinity, minExclusive, maxExclusive }, v) {
  return (minExclusive ? v <= min : v < min) || (maxExclusive ? v >= max : v > max);
}

/** The bench's mode pairs, "dyno/engine" (engine_core.config.MODE_PAIRS). */
export const MODE_PAIRS = {
  "speed/throttle": "n/α",
  "torque/throttle": "T/α",
  "off/throttle": "off/α",
  "speed/torque": "n/T",
  "torque/speed": "T/n",
};

const sweepStep = (n) => ({
  label: `${n} rpm`,
  dyno_mode: "speed",
  engine_mode: "throttle",
  setpoint_rpm: n,
  load_torque_nm: "",
  engine_torque_nm: "",
  throttle_deg: 8,
  speed_rpm_per_s: 1000,
  band_rpm: 5,
  hold_s: 0.5,
  timeout_s: 10,
  dwell_s: 1.5,
  record_s: 1,
});
const PRESET = [1500, 2000, 2500, 3000, 3500].map(sweepStep);

export async function renderSequences(root) {
  const bounds = await stepBounds();
  const view = (window.sequenceView = { steps: PRESET.map((s) => ({ ...s })), invalid: 0 });
  const body = el("tbody");
  const msg = el("div", { class: "form-error", id: "seq-msg", role: "alert" });
  const name = el("input", { type: "text", id: "seq-name", value: "speed sweep", maxlength: 100, "aria-label": "Sequence name" });
  const saved = el("select", { id: "seq-load", "aria-label": "Stored sequences" });
  const rtf = el("input", {
    type: "number",
    id: "seq-rtf",
    min: 0.1,
    max: 100,
    step: 0.1,
    value: 1,
    style: "width: 70px",
    "aria-label": "Real-time factor",
  });
  const runLive = el("button", { class: "btn primary", id: "seq-run-live", text: "Run live" });
  const runBatch = el("button", { class: "btn", id: "seq-run-batch", text: "Run as batch" });
  const controller = el(
    "select",
    { id: "seq-controller", "aria-label": "Speed controller of T/n steps" },
    [
      ["gain_scheduled", "gain-scheduled PID"],
      ["gain_scheduled_dob", "gain-scheduled PID + DOB"],
      ["fixed_pid", "fixed PID"],
    ].map(([v, t]) => el("option", { value: v, text: t })),
  );
  const preview = el("div", { class: "chart", id: "seq-preview", style: "height: 300px" });

  function cellError(step, key, raw) {
    const unit = COLS.find((c) => c[0] === key)[2];
    const b = bounds.cols[key];
    if (String(raw).trim() === "") {
      if (!b.optional) return "required";
      if (key === "setpoint_rpm" && step.dyno_mode === "speed") return "speed mode needs a setpoint";
      if (key === "setpoint_rpm" && step.engine_mode === "speed") return "T/n needs the engine's speed setpoint";
      if (key === "engine_torque_nm" && step.engine_mode === "torque") return "n/T needs an engine torque setpoint";
      return "";
    }
    if (key === "throttle_deg" && (step.engine_mode || "throttle") !== "throttle")
      return "the engine's controller holds the throttle: leave it empty";
    const v = Number(raw);
    if (!Number.isFinite(v)) return "enter a number";
    if (outOfRange(b, v)) return rangeText(b, unit);
    if (key === "record_s" && v > Number(step.dwell_s)) return "must not exceed the dwell";
    return "";
  }

  function toDoc() {
    return view.steps.map((s) => {
      const n = (k) => (String(s[k]).trim() === "" ? undefined : Number(s[k]));
      const engineMode = s.engine_mode || "throttle";
      const step = {
        label: s.label,
        dyno_mode: s.dyno_mode,
        engine_mode: engineMode,
        dwell_s: n("dwell_s"),
        record_s: n("record_s"),
      };
      const keys = ["setpoint_rpm", "load_torque_nm", "throttle_deg", ...(engineMode === "torque" ? ["engine_torque_nm"] : [])];
      for (const k of keys) if (n(k) !== undefined) step[k] = n(k);
      if (n("speed_rpm_per_s") !== undefined) step.ramps = { speed_rpm_per_s: n("speed_rpm_per_s") };
      if (n("band_rpm") !== undefined) step.settle = { band_rpm: n("band_rpm"), hold_s: n("hold_s"), timeout_s: n("timeout_s") }; // empty: the schema's default
      return step;
    });
  }

  function render() {
    view.invalid = 0;
    body.replaceChildren(
      ...view.steps.map((s, i) => {
        const cells = COLS.map(([key, , unit]) => {
          const input = el("input", {
            type: "number",
            step: "any",
            value: s[key] ?? "",
            min: bounds.cols[key].min,
            max: bounds.cols[key].max,
            name: `${key}-${i}`,
            "aria-label": `step ${i + 1} ${key} [${unit}]`,
          });
          const check = () => {
            const err = cellError(s, key, input.value);
            input.classList.toggle("cell-invalid", Boolean(err));
            input.title = err;
            return err;
          };
          input.addEventListener("input", () => {
            s[key] = input.value;
            render();
            focusCell(key, i);
          });
          if (check()) view.invalid += 1;
          return el("td", {}, input);
        });
        const label = el("input", {
          type: "text",
          value: s.label,
          maxlength: 100,
          name: `label-${i}`,
          "aria-label": `step ${i + 1} label`,
        });
        label.addEventListener("change", () => {
          s.label = label.value;
        });
        const mode = el(
          "select",
          { name: `mode-${i}`, "aria-label": `step ${i + 1} dyno mode` },
          bounds.dynoModes.map((v) => el("option", { value: v, text: v, selected: v === s.dyno_mode })),
        );
        mode.addEventListener("change", () => {
          s.dyno_mode = mode.value;
          if (mode.value !== "speed" && s.engine_mode !== "speed") s.band_rpm = "";
          render();
        });
        const engineMode = s.engine_mode || "throttle";
        const engine = el(
          "select",
          { name: `engine-mode-${i}`, "aria-label": `step ${i + 1} engine mode` },
          bounds.engineModes.map((v) => el("option", { value: v, text: v, selected: v === engineMode })), // short: the column says "Engine mode"
        );
        const pair = MODE_PAIRS[`${s.dyno_mode}/${engineMode}`];
        engine.classList.toggle("cell-invalid", !pair);
        engine.title = pair
          ? `mode pair ${pair}`
          : `dyno ${s.dyno_mode} with engine ${engineMode} is not a mode pair; the pairs are ${Object.values(MODE_PAIRS).join(", ")}`;
        if (!pair) view.invalid += 1;
        engine.addEventListener("change", () => {
          s.engine_mode = engine.value;
          if (engine.value !== "throttle") s.throttle_deg = ""; // the engine's controller holds the throttle
          if (engine.value === "speed") s.dyno_mode = "torque"; // T/n: the dyno holds the load
          if (engine.value === "torque") s.dyno_mode = "speed"; // n/T: the dyno holds the speed
          render();
        });
        const btn = (text, title, fn, disabled = false) => {
          const b = el("button", { class: "btn small", text, title, disabled });
          b.addEventListener("click", fn);
          return b;
        };
        return el(
          "tr",
          { id: `seq-step-${i}` },
          el("td", { text: String(i + 1) }),
          el("td", {}, label),
          el("td", {}, mode),
          el("td", {}, engine),
          ...cells,
          el(
            "td",
            { class: "seq-moves" },
            btn("↑", "move up", () => move(i, -1), i === 0),
            btn("↓", "move down", () => move(i, 1), i === view.steps.length - 1),
            btn(
              "✕",
              "remove",
              () => {
                view.steps.splice(i, 1);
                render();
              },
              view.steps.length === 1,
            ),
          ),
        );
      }),
    );
    runLive.disabled = runBatch.disabled = view.invalid > 0;
    msg.textContent = view.invalid ? `${view.invalid} cell(s) need fixing before the sequence can run` : "";
    drawPreview();
  }
  function focusCell(key, i) {
    const c = body.querySelector(`input[name='${key}-${i}']`);
    if (c) {
      c.focus();
      const v = c.value;
      c.value = "";
      c.value = v;
    }
  }
  function move(i, d) {
    const [s] = view.steps.splice(i, 1);
    view.steps.splice(i + d, 0, s);
    render();
  }

  // the set-point profile as the runner will apply it (settling assumed as soon as the ramp ends)
  function profile() {
    let t = 0,
      sp = 2000,
      thr = 5;
    const ts = [0],
      sps = [sp],
      thrs = [thr];
    for (const s of view.steps) {
      const target = String(s.setpoint_rpm).trim() === "" ? sp : Number(s.setpoint_rpm);
      const rate = Number(s.speed_rpm_per_s) || 0;
      if (String(s.throttle_deg).trim() !== "") thr = Number(s.throttle_deg);
      const ramp = rate > 0 ? Math.abs(target - sp) / rate : 0;
      ts.push(t);
      sps.push(sp);
      thrs.push(thr);
      t += ramp;
      sp = target;
      ts.push(t);
      sps.push(sp);
      thrs.push(thr);
      t += (String(s.band_rpm).trim() === "" ? 0 : Number(s.hold_s) || 0) + (Number(s.dwell_s) || 0);
      ts.push(t);
      sps.push(sp);
      thrs.push(thr);
    }
    return { ts, sps, thrs };
  }
  let plotted = false;
  async function drawPreview() {
    if (!window.Plotly) return;
    const { ts, sps, thrs } = profile();
    const layout = {
      title: { text: "Set-point profile (preview)", font: { size: 13 } },
      paper_bgcolor: "#151b24",
      plot_bgcolor: "#10151d",
      font: { color: "#d8e0ea", size: 11 },
      margin: { l: 60, r: 60, t: 36, b: 40 },
      xaxis: { title: { text: "time [s]" }, gridcolor: "#283242" },
      yaxis: { title: { text: "speed setpoint [rpm]" }, gridcolor: "#283242" },
      yaxis2: { title: { text: "throttle [deg]" }, overlaying: "y", side: "right", showgrid: false },
      legend: { orientation: "h", y: -0.25 },
    };
    const data = [
      { x: ts, y: sps, name: "speed setpoint [rpm]", mode: "lines", line: { color: "#4cc9f0" } },
      { x: ts, y: thrs, name: "throttle [deg]", mode: "lines", yaxis: "y2", line: { color: "#f9a03f", dash: "dot" } },
    ];
    await (plotted
      ? window.Plotly.react(preview, data, layout, { displaylogo: false, responsive: true })
      : window.Plotly.newPlot(preview, data, layout, { displaylogo: false, responsive: true }));
    plotted = true;
    view.previewPoints = ts.length;
  }

  const stored = () => JSON.parse(localStorage.getItem(STORE) || "{}");
  function refreshSaved() {
    saved.replaceChildren(
      el("option", { value: "", text: "— stored sequences —" }),
      ...Object.keys(stored()).map((k) => el("option", { value: k, text: k })),
    );
  }
  const saveBtn = el("button", { class: "btn small", id: "seq-save", text: "Save" });
  saveBtn.addEventListener("click", () => {
    if (!name.value.trim()) {
      msg.textContent = "Name the sequence to save it";
      return;
    }
    localStorage.setItem(STORE, JSON.stringify({ ...stored(), [name.value.trim()]: view.steps }));
    refreshSaved();
    toast(`Sequence "${name.value.trim()}" saved in this browser`, "ok");
  });
  saved.addEventListener("change", () => {
    const s = stored()[saved.value];
    if (s) {
      view.steps = s.map((x) => ({ ...x }));
      name.value = saved.value;
      render();
    }
  });
  const addBtn = el("button", { class: "btn small", id: "seq-add", text: "Add step" });
  addBtn.addEventListener("click", () => {
    const last = view.steps[view.steps.length - 1];
    view.steps.push({ ...(last || sweepStep(2000)), label: `step ${view.steps.length + 1}` });
    render();
  });

  async function submit(kind) {
    msg.textContent = "";
    const sequence = toDoc();
    const doc = { kind, label: name.value.trim(), sequence, max_duration_s: 600 };
    // closed-loop engine modes need their controllers, designed when the session starts
    if (sequence.some((st) => st.engine_mode !== "throttle")) doc.engine_control = { speed_controller: controller.value };
    if (kind === "live") doc.realtime_factor = Number(rtf.value) || 1;
    try {
      const created = await api.createRun(doc);
      if (kind === "live") {
        const lease = await api.lease(created.id, null);
        held.set({ id: created.id, token: lease.token, rtf: doc.realtime_factor });
        location.hash = "#/bench/live"; // the console attaches to the session this tab holds
      } else location.hash = `#/runs/${created.id}`;
    } catch (e) {
      msg.textContent = e.field ? `${e.field}: ${humanize(e)}` : humanize(e);
    }
  }
  runLive.addEventListener("click", () => submit("live"));
  runBatch.addEventListener("click", () => submit("sequence"));

  root.append(
    el("div", { class: "page-head" }, el("h1", { text: "Test sequence" })),
    el(
      "section",
      { class: "panel" },
      el("div", { class: "btn-row seq-tools" }, el("span", { class: "small", text: "Name" }), name, saveBtn, saved, addBtn),
      el(
        "div",
        { class: "scroll", id: "seq-table-box" },
        el(
          "table",
          { class: "alarm-tbl seq-tbl", id: "seq-table" },
          el(
            "thead",
            {},
            el(
              "tr",
              {},
              ["#", "Label", "Dyno mode", "Engine mode", ...COLS.map(([, h, u]) => `${h} [${u}]`), ""].map((h) =>
                el("th", { text: h }),
              ),
            ),
          ),
          body,
        ),
      ),
      el("p", {
        class: "muted small",
        text: "Modes pair the dyno with the engine: n/α, T/α, off/α (throttle position), n/T (dyno speed, engine torque control) and T/n (dyno torque, engine speed control on the cruise controller chosen below; its models are identified when the run starts). Empty cells leave a set-point as it is; a settle band makes the step wait until the speed is within ± band of its setpoint for the hold time (failing after the timeout). A record time > 0 stores the stationary point: mean ± std of every channel over the dwell's last seconds.",
      }),
      msg,
      el(
        "div",
        { class: "btn-row seq-tools" },
        runLive,
        el("span", { class: "small", text: "at" }),
        rtf,
        el("span", { class: "small", text: "× real time" }),
        runBatch,
        el("span", { class: "small", text: "T/n speed controller" }),
        controller,
      ),
    ),
    el("section", { class: "panel" }, preview),
  );
  refreshSaved();
  await loadPlotly();
  render();
  return () => {
    if (window.Plotly) window.Plotly.purge(preview);
  };
}
