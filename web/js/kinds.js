// Identify / Validate / Cruise / Paper pages: forms on the server's run schemas
// (engine_core.config: IdentificationConfig, ValidationConfig, CruiseConfig, PaperConfig),
// a run with progress and cancel, then the result panels of studies.js on the same page.
// `#/<page>?run=<id>` re-shows a run's results (the page sets it when a run starts).
import { api } from "./api.js";
import {
  el,
  fmt,
  fmtDate,
  buildForm,
  humanize,
  statusBadge,
  warningBadge,
  nest,
  progressBar,
  toast,
  debounce,
  validateField,
} from "./ui.js";
import { plotChannels, loadPlotly } from "./charts.js";
import { renderStudy, savedGains, PAPER_RAMPS, CONTROLLER_NAMES, METHOD_SHORT, METHOD_COLORS } from "./studies.js";
import { setStatus } from "./app.js";
import { withSchema } from "./schema.js";

const ACTIVE = ["queued", "running"];

const CHECK_AT_LEAST_ONE = (what) => (v) => (v.length ? "" : `choose at least one ${what}`);
const exIs =
  (...types) =>
  (v) =>
    types.includes(v["excitation.type"]);
const loadIs =
  (...types) =>
  (v) =>
    types.includes(v["load.type"]);
const dropNull = (o) =>
  Object.fromEntries(
    Object.entries(o).filter(([, x]) => x !== null && x !== undefined && !(typeof x === "number" && Number.isNaN(x))),
  );

function parseList(text) {
  return String(text)
    .split(/[,;\s]+/)
    .filter(Boolean)
    .map(Number);
}

const PAGES = {
  identify: {
    kind: "identification",
    title: "Identify",
    intro:
      "Closed-loop identification (paper §3–4): the dyno holds the operating speed while the throttle is excited around its operating point (chirp, Eq. 18; multisine or PRBS). Engine torque is rebuilt from the speed error (Eq. 17) and each selected estimator fits a throttle → torque model, scored on held-out chirp and step records.",
    specs: (f) => [
      { path: "label", label: "Label", type: "text", value: "", maxLength: 200, placeholder: "optional" },
      { path: "throttle_deg", label: "Operating throttle", unit: "deg", type: "number", step: 0.5 },
      { path: "speed_rpm", label: "Operating speed", unit: "rpm", type: "number", step: 50 },
      {
        path: "excitation.type",
        label: "Excitation",
        type: "select",
        value: "chirp",
        options: [
          ["chirp", "Chirp (Eq. 18)"],
          ["multisine", "Multisine"],
          ["prbs", "PRBS"],
        ],
      },
      {
        path: "excitation.amplitude_deg",
        label: "Amplitude A",
        unit: "deg",
        type: "number",
        value: "",
        optional: true,
        step: 0.1,
        placeholder: "automatic",
        help: "blank = automatic per operating point (≈ ±12 Nm torque swing)",
      },
      {
        path: "excitation.start_hz",
        label: "Start frequency f₁",
        unit: "Hz",
        type: "number",
        step: 0.1,
        show: exIs("chirp", "multisine"),
        check: (f1) => {
          const f2 = f().num("excitation.end_hz");
          return Number.isFinite(f2) && f1 >= f2 ? "must be below the end frequency" : "";
        },
      },
      {
        path: "excitation.end_hz",
        label: "End frequency f₂",
        unit: "Hz",
        type: "number",
        step: 0.5,
        show: exIs("chirp", "multisine"),
        help: "below 0.4 × the decimation rate",
        check: (f2) => {
          const f1 = f().num("excitation.start_hz"),
            dec = f().num("decimate_to_hz");
          if (Number.isFinite(f1) && f2 <= f1) return "must exceed the start frequency";
          if (Number.isFinite(dec) && f2 >= 0.4 * dec)
            return `must stay below 0.4 × decimation rate = ${+(0.4 * dec).toFixed(3)} Hz`;
          return "";
        },
      },
      {
        path: "excitation.duration_s",
        label: "Record length N",
        unit: "s",
        type: "number",
        step: 1,
        check: (d) => {
          const n = 1 + f().val("validation").length;
          return d * n > 600 ? `${n} records × ${d} s = ${d * n} s exceeds the 600 s run limit` : "";
        },
      },
      { path: "excitation.n_tones", label: "Tones", type: "int", show: exIs("multisine") },
      { path: "excitation.bit_time_s", label: "PRBS bit time", unit: "s", type: "number", step: 0.01, show: exIs("prbs") },
      { path: "excitation.seed", label: "Excitation seed", type: "int", show: exIs("multisine", "prbs") },
      {
        path: "methods",
        label: "Model types",
        type: "checks",
        value: ["ss", "narx", "hw", "tf"],
        wide: true,
        options: [
          ["ss", "State space (N4SID)"],
          ["narx", "NARX"],
          ["hw", "Hammerstein–Wiener"],
          ["tf", "Transfer function"],
        ],
        check: CHECK_AT_LEAST_ONE("model type"),
      },
      {
        path: "validation",
        label: "Held-out records",
        type: "checks",
        value: ["chirp", "steps"],
        options: [
          ["chirp", "Down-chirp"],
          ["steps", "Steps"],
        ],
      },
      {
        path: "output",
        label: "Torque output",
        type: "select",
        value: "reconstructed",
        options: [
          ["reconstructed", "Reconstructed (Eq. 17)"],
          ["flange", "Flange sensor"],
        ],
      },
      { path: "filter_order", label: "Filter order", type: "int", value: 2 },
      { path: "filter_cutoff_hz", label: "Filter cutoff", unit: "Hz", type: "number", value: 15 },
      { path: "decimate_to_hz", label: "Decimate to", unit: "Hz", type: "number", step: 10 },
      { path: "ss_order", label: "State-space order", type: "int", value: 2 },
      { path: "noise.speed_noise_rpm", label: "Speed sensor noise", unit: "rpm", type: "number", step: 0.1 },
      { path: "seed", label: "Noise seed", type: "int", value: 0 },
    ],
    build: (v) => {
      const x = { ...v };
      if (x["excitation.type"] !== "multisine") {
        delete x["excitation.n_tones"];
      }
      if (x["excitation.type"] !== "prbs") delete x["excitation.bit_time_s"];
      if (x["excitation.type"] === "chirp") delete x["excitation.seed"];
      if (x["excitation.type"] === "prbs") {
        delete x["excitation.start_hz"];
        delete x["excitation.end_hz"];
      }
      return nest(dropNull(x));
    },
    preview: "chirp",
  },
  validate: {
    kind: "validation",
    title: "Validate",
    intro:
      "Closed-loop validation (paper §5, Fig. 15): SS / NARX / HW models are identified at the operating point, then each replaces the engine in a torque PI loop that drives the throttle; its torque is compared with the bench engine's on the paper's reference sequences and your own steps.",
    specs: (f) => [
      { path: "label", label: "Label", type: "text", value: "", maxLength: 200, placeholder: "optional" },
      {
        path: "model_source",
        label: "Models",
        type: "select",
        wide: true,
        value: "identify",
        options: [
          ["identify", "Identify new models at the operating point"],
          ["stored", "Stored models (identified by earlier runs)"],
        ],
      },
      { path: "throttle_deg", label: "Identification throttle", unit: "deg", type: "number", step: 0.5, show: identifyNew },
      { path: "speed_rpm", label: "Speed", unit: "rpm", type: "number", step: 50 },
      {
        path: "methods",
        label: "Model types",
        type: "checks",
        wide: true,
        value: ["ss", "narx", "hw"],
        options: [
          ["ss", "State space"],
          ["narx", "NARX"],
          ["hw", "Hammerstein–Wiener"],
        ],
        check: CHECK_AT_LEAST_ONE("model"),
        show: identifyNew,
      },
      {
        path: "model_ids",
        label: "Stored models (up to 3, one per model type, one operating point)",
        type: "picker",
        wide: true,
        show: (v) => !identifyNew(v),
        columns: ["Model", "Type", "Operating point", "Run", "Created"],
        empty: "No stored models yet: run an identification first.",
        check: (ids) => checkStoredModels(ids, f),
      },
      {
        path: "sequences",
        label: "Reference sequences",
        type: "checks",
        value: ["full_range", "60_74_nm", "63_64_nm"],
        wide: true,
        options: [
          ["full_range", "Full range"],
          ["60_74_nm", "60 → 74 Nm"],
          ["63_64_nm", "63 → 64 Nm"],
        ],
        check: (v) => (v.length || f().val("user_steps").length ? "" : "choose a sequence or add user steps"),
      },
      {
        path: "ms_max",
        label: "Torque PI bound Ms,max",
        type: "number",
        step: 0.05,
        help: "the PI is tuned on the SS model by the cruise PIDs' rule",
      },
      {
        path: "kp_deg_per_nm",
        label: "PI gain Kp (hand-set)",
        unit: "deg/Nm",
        type: "number",
        value: "",
        optional: true,
        step: 0.001,
        placeholder: "tuned",
        help: "blank = tuned to Ms,max; give both gains to set them by hand",
      },
      {
        path: "ki_deg_per_nm_s",
        label: "PI gain Ki (hand-set)",
        unit: "deg/(Nm·s)",
        type: "number",
        value: "",
        optional: true,
        step: 0.05,
        placeholder: "tuned",
        check: (v) =>
          (v === "" || v === null) === (f().val("kp_deg_per_nm") === "" || f().val("kp_deg_per_nm") === null)
            ? ""
            : "give Kp and Ki together, or leave both blank",
      },
      { path: "noise.speed_noise_rpm", label: "Speed sensor noise", unit: "rpm", type: "number", step: 0.1 },
      { path: "seed", label: "Noise seed", type: "int", value: 0 },
      {
        path: "user_steps",
        label: "User torque steps",
        type: "pairs",
        wide: true,
        value: [],
        empty: "optional: (time after pre-roll, torque reference) pairs, each held to the next",
        columns: [
          { label: "Time", unit: "s", min: 0, max: 86400, step: 0.5 },
          { label: "Torque", unit: "Nm", min: 0, max: 200, step: 1 },
        ],
      },
    ],
    build: (v) => {
      const x = { ...v };
      if (identifyNew(x)) delete x.model_ids;
      else {
        delete x.throttle_deg;
        delete x.methods;
      }
      delete x.model_source;
      return nest(dropNull(x));
    },
    mount: mountModelPicker((m) => VALIDATABLE.includes(m), "models are not validated in the torque loop (SS, NARX and HW are)"),
  },
  cruise: {
    kind: "cruise",
    title: "Cruise",
    intro:
      "Cruise control (paper §6–7): the dyno applies a load torque while the throttle holds the speed. PIDs are tuned per scheduling point on identified SS models (Ms bound), blended by throttle (gain scheduling), optionally with a disturbance observer (DOB) that cancels the load.",
    specs: (f) => [
      { path: "label", label: "Label", type: "text", value: "", maxLength: 200, placeholder: "optional" },
      { path: "speed_rpm", label: "Speed reference", unit: "rpm", type: "number", step: 50 },
      {
        path: "model_source",
        label: "Scheduling models",
        type: "select",
        wide: true,
        value: "identify",
        options: [
          ["identify", "Identify SS and TF models at each scheduling point"],
          ["stored", "Stored SS and TF models (from earlier runs)"],
        ],
      },
      {
        path: "model_ids",
        label: "Stored models (one SS and one TF per scheduling point; points left out are identified)",
        type: "picker",
        wide: true,
        show: (v) => !identifyNew(v),
        columns: ["Model", "Type", "Operating point", "Run", "Created"],
        empty: "No stored models yet: run an identification (SS and TF) or a cruise run first.",
        check: (ids) => checkCruiseModels(ids, f),
      },
      { path: "duration_s", label: "Duration", unit: "s", type: "number", step: 1 },
      {
        path: "load.type",
        label: "Load profile",
        type: "select",
        value: "paper_up",
        wide: true,
        options: [
          ["paper_up", "Paper ramp up (10 → 70 Nm)"],
          ["paper_down", "Paper ramp down (70 → 10 Nm)"],
          ["ramp", "Ramp (custom)"],
          ["steps", "Steps"],
          ["sine", "Sine"],
          ["table", "Table (time, torque)"],
        ],
      },
      { path: "load.start_nm", label: "Ramp start load", unit: "Nm", type: "number", show: loadIs("ramp") },
      { path: "load.end_nm", label: "Ramp end load", unit: "Nm", type: "number", show: loadIs("ramp") },
      { path: "load.start_s", label: "Start time", unit: "s", type: "number", show: loadIs("ramp", "sine") },
      {
        path: "load.end_s",
        label: "Ramp end time",
        unit: "s",
        type: "number",
        show: loadIs("ramp"),
        check: (v) => {
          const s = f().num("load.start_s");
          return Number.isFinite(s) && v <= s ? "must be later than the start time" : "";
        },
      },
      { path: "load.initial_nm", label: "Initial load", unit: "Nm", type: "number", show: loadIs("steps") },
      { path: "load.offset_nm", label: "Sine offset", unit: "Nm", type: "number", show: loadIs("sine") },
      { path: "load.amplitude_nm", label: "Sine amplitude", unit: "Nm", type: "number", show: loadIs("sine") },
      { path: "load.frequency_hz", label: "Sine frequency", unit: "Hz", type: "number", step: 0.05, show: loadIs("sine") },
      {
        path: "load.steps",
        label: "Load steps",
        type: "pairs",
        wide: true,
        value: [
          [5, 40],
          [15, 60],
        ],
        show: loadIs("steps"),
        minRows: 1,
        columns: [
          { label: "Time", unit: "s", min: 0, max: 86400, step: 0.5 },
          { label: "Load", unit: "Nm", min: -300, max: 300, step: 1 },
        ],
      },
      {
        path: "load.points",
        label: "Load table (linear between points)",
        type: "pairs",
        wide: true,
        value: [
          [0, 20],
          [5, 20],
          [10, 60],
          [20, 60],
          [25, 30],
        ],
        show: loadIs("table"),
        minRows: 1,
        columns: [
          { label: "Time", unit: "s", min: 0, max: 86400, step: 0.5 },
          { label: "Load", unit: "Nm", min: -300, max: 300, step: 1 },
        ],
      },
      {
        path: "controllers",
        label: "Controllers",
        type: "checks",
        wide: true,
        value: ["fixed_pid", "gain_scheduled", "gain_scheduled_dob"],
        options: Object.entries(CONTROLLER_NAMES),
        check: CHECK_AT_LEAST_ONE("controller"),
      },
      { path: "dob.q_cutoff_hz", label: "DOB Q-filter cutoff", unit: "Hz", type: "number", step: 0.5 },
      {
        path: "dob.q_order",
        label: "DOB Q-filter order",
        type: "int",
        value: "",
        optional: true,
        placeholder: "automatic",
        help: "blank = the model's relative degree",
      },
      {
        path: "dob.model",
        label: "DOB model",
        type: "select",
        value: "scheduled",
        wide: true,
        options: [
          ["scheduled", "Scheduled (one per point)"],
          ["single", "Single (5 deg, paper)"],
        ],
      },
      { path: "ms_max", label: "Sensitivity bound Ms,max", type: "number", step: 0.05 },
      {
        path: "schedule_throttle_deg",
        label: "Scheduling points",
        unit: "deg",
        type: "text",
        value: "3, 5, 10",
        help: "1–6 increasing throttles, 1–30 deg",
        check: (t) => {
          const v = parseList(t);
          if (!v.length || v.length > 6) return "give 1 to 6 throttles";
          if (v.some((x) => !Number.isFinite(x) || x < 1 || x > 30)) return "each throttle must be between 1 and 30 deg";
          return v.some((x, i) => i && x <= v[i - 1]) ? "throttles must increase strictly" : "";
        },
      },
      { path: "band_rpm", label: "Recovery band", unit: "rpm", type: "number", value: 5 },
      {
        path: "gains_source",
        label: "PID gains",
        type: "select",
        value: "tuned",
        wide: true,
        options: [
          ["tuned", "Tuned per point (Ms bound)"],
          ["saved", "Saved from the tuner where there are any (design table marks them)"],
        ],
        check: (src) => {
          if (src !== "saved") return "";
          const saved = savedGains();
          const speed = f().num("speed_rpm");
          if (!saved)
            return "no gains are saved in this browser: tune a point in the tuner below and save it, or choose “Tuned per point”";
          const have = Object.keys(saved.points).map(Number);
          const hit = parseList(f().val("schedule_throttle_deg")).filter((a) => have.includes(a));
          if (saved.speed_rpm !== speed || !hit.length)
            return `the saved gains are for ${saved.speed_rpm} rpm at ${have.join(", ")} deg, none of this run's points at ${speed} rpm; save gains for them in the tuner, or choose “Tuned per point”`;
          return "";
        },
      },
      {
        path: "robustness",
        label: "Robustness table",
        type: "select",
        value: "no",
        options: [
          ["no", "No"],
          ["yes", "Yes: GS, GS + DOB, fixed PID on perturbed plants (≈ 33 extra runs)"],
        ],
        wide: true,
      },
      { path: "noise.speed_noise_rpm", label: "Speed sensor noise", unit: "rpm", type: "number", step: 0.1 },
      { path: "seed", label: "Noise seed", type: "int", value: 0 },
    ],
    build: (v) => {
      const doc = {
        label: v.label,
        seed: v.seed,
        speed_rpm: v.speed_rpm,
        duration_s: v.duration_s,
        controllers: v.controllers,
        ms_max: v.ms_max,
        band_rpm: v.band_rpm,
        robustness: v.robustness === "yes",
        schedule_throttle_deg: parseList(v.schedule_throttle_deg),
        noise: { speed_noise_rpm: v["noise.speed_noise_rpm"] },
        dob: dropNull({ q_cutoff_hz: v["dob.q_cutoff_hz"], q_order: v["dob.q_order"], model: v["dob.model"] }),
        load: cruiseLoad(v),
      };
      if (!identifyNew(v)) doc.model_ids = v.model_ids;
      const saved = savedGains();
      if (v.gains_source === "saved" && saved && saved.speed_rpm === v.speed_rpm) {
        doc.gains = doc.schedule_throttle_deg
          .filter((a) => saved.points[String(a)])
          .map((a) => ({ throttle_deg: a, ...saved.points[String(a)] }));
      }
      return doc;
    },
    preview: "load",
    mount: mountModelPicker((m) => ["ss", "tf"].includes(m), "models do not schedule a cruise controller (SS and TF models do)"),
  },
  paper: {
    kind: "paper",
    title: "Paper",
    intro:
      "Reproduces the paper end to end with its settings: identification at 5 deg / 2000 rpm (SS, NARX, HW, TF), closed-loop validation on the three torque sequences, cruise-controller design and the 10 → 70 / 70 → 10 Nm load ramps with every controller (the fairness row “GS PID at the DOB's Ms” included), and the robustness table. Our numbers are shown beside the paper's published ones, with their ratio.",
    specs: () => [
      { path: "label", label: "Label", type: "text", value: "", maxLength: 200, placeholder: "optional" },
      { path: "seed", label: "Seed", type: "int", value: 0 },
    ],
    build: (v) => nest(v),
  },
};

// ---- stored-model picker (Validate, Cruise) ----
const identifyNew = (v) => v.model_source !== "stored";
const VALIDATABLE = ["ss", "narx", "hw"];
const storedModels = new Map(); // id -> {id, run_id, name, created_at, method, throttle_deg, speed_rpm}

function checkStoredModels(ids, f) {
  if (!ids.length) return "choose at least one stored model";
  if (ids.length > 3) return `choose at most 3 models (${ids.length} chosen)`;
  const picked = ids.map((id) => storedModels.get(id)).filter(Boolean);
  const speed = f().num("speed_rpm");
  const otherSpeed = picked.find((m) => m.speed_rpm !== null && Number.isFinite(speed) && m.speed_rpm !== speed);
  if (otherSpeed) return `${otherSpeed.name} was identified at ${otherSpeed.speed_rpm} rpm; the validation runs at ${speed} rpm`;
  const wrongKind = picked.filter((m) => m.method && !VALIDATABLE.includes(m.method));
  if (wrongKind.length) return `${wrongKind.map((m) => m.name).join(", ")}: only SS, NARX and HW models can be validated`;
  const byMethod = {};
  for (const m of picked) if (m.method) (byMethod[m.method] ??= []).push(m);
  const dup = Object.entries(byMethod).find(([, ms]) => ms.length > 1);
  if (dup)
    return `choose one model per type: ${dup[1].length} ${METHOD_SHORT[dup[0]] || dup[0]} models are chosen (${dup[1].map((m) => m.name).join("; ")})`;
  const ops = [...new Set(picked.filter((m) => m.throttle_deg !== null).map((m) => m.throttle_deg))];
  if (ops.length > 1)
    return `the models come from different operating points (${ops
      .sort((a, b) => a - b)
      .map((o) => `${o} deg`)
      .join(", ")}): choose models of one operating point`;
  return "";
}

/** Stored models for a cruise design: one SS and one TF per scheduling point, at the design's speed. */
function checkCruiseModels(ids, f) {
  if (!ids.length) return "choose the SS and TF models of at least one scheduling point";
  const points = parseList(f().val("schedule_throttle_deg") || "");
  const speed = f().num("speed_rpm");
  const byPoint = new Map();
  for (const m of ids.map((id) => storedModels.get(id)).filter(Boolean)) {
    if (m.method && !["ss", "tf"].includes(m.method)) return `${m.name}: only SS and TF models schedule a cruise controller`;
    if (m.speed_rpm !== null && Number.isFinite(speed) && m.speed_rpm !== speed)
      return `${m.name} was identified at ${m.speed_rpm} rpm; the speed reference is ${speed} rpm`;
    if (m.throttle_deg === null) continue;
    if (points.length && !points.includes(m.throttle_deg))
      return `${m.name}: ${m.throttle_deg} deg is not a scheduling point (${points.join(", ")} deg)`;
    const got = byPoint.get(m.throttle_deg) || [];
    if (got.includes(m.method)) return `two ${METHOD_SHORT[m.method] || m.method} models are chosen for ${m.throttle_deg} deg`;
    byPoint.set(m.throttle_deg, [...got, m.method]);
  }
  for (const [a, got] of byPoint)
    if (got.length !== 2)
      return `the ${a} deg point needs an SS and a TF model (only ${METHOD_SHORT[got[0]] || got[0]} is chosen)`;
  return "";
}

function mountModelPicker(pickable, notPickable) {
  return (form, query) => mountPicker(form, query, pickable, notPickable);
}

async function mountPicker(form, query, pickable, notPickable) {
  const wrap = form.byPath.get("model_ids");
  const box = wrap._input;
  const preset = (query.get("models") || "").split(",").filter(Boolean);
  if (preset.length) {
    form.byPath.get("model_source")._input.value = "stored";
    form.refresh();
  }
  try {
    const list = await api.listModels({ limit: 100 });
    storedModels.clear();
    const items = list.items.map((m) => {
      const info = { ...m }; // type and operating point are typed fields of the stored model, never parsed from its name
      storedModels.set(m.id, info);
      const disabled = info.method && !pickable(info.method) ? `${METHOD_SHORT[info.method] || info.method} ${notPickable}` : "";
      return {
        value: m.id,
        title: `${m.name} (model ${m.id})`,
        disabled,
        cells: [
          el(
            "span",
            { class: "model-name" },
            m.name || m.id,
            el("span", {
              class: "muted small",
              text: ` · ${m.fit_percent == null ? "fit —" : `fit ${fmt(m.fit_percent, 1)} %`} · order ${m.order ?? "—"} · ${m.source === "dataset" ? "measured dataset" : "simulated run"}`,
            }),
          ),
          info.method
            ? el(
                "span",
                { class: "method-name" },
                el("span", { class: "swatch", style: `background:${METHOD_COLORS[info.method] || "#6b7889"}` }),
                ` ${METHOD_SHORT[info.method] || info.method}`,
              )
            : el("span", { class: "muted", text: "?" }),
          info.throttle_deg !== null
            ? `${fmt(info.throttle_deg, 1)} deg${info.speed_rpm ? ` · ${fmt(info.speed_rpm, 0)} rpm` : ""}`
            : el("span", { class: "muted", text: "not recorded" }),
          el("a", { href: `#/runs/${m.run_id}`, text: m.run_id.slice(0, 8), title: `run ${m.run_id}` }),
          el("span", { class: "nowrap", text: fmtDate(m.created_at) }),
        ],
      };
    });
    box.setItems(
      items,
      list.total > items.length
        ? `Showing the newest ${items.length} of ${list.total} stored models.`
        : `${list.total} stored model${list.total === 1 ? "" : "s"}, newest first.`,
    );
    if (preset.length) box.select(preset);
  } catch (e) {
    box.setItems([], `Stored models could not be listed: ${humanize(e)}`);
  }
  window.kindView.storedModels = storedModels.size;
}

function cruiseLoad(v) {
  const t = v["load.type"];
  if (t === "paper_up") return { ...PAPER_RAMPS.ramp_up };
  if (t === "paper_down") return { ...PAPER_RAMPS.ramp_down };
  if (t === "ramp")
    return {
      type: "ramp",
      start_nm: v["load.start_nm"],
      end_nm: v["load.end_nm"],
      start_s: v["load.start_s"],
      end_s: v["load.end_s"],
    };
  if (t === "steps") return { type: "steps", initial_nm: v["load.initial_nm"], steps: v["load.steps"] };
  if (t === "sine")
    return {
      type: "sine",
      offset_nm: v["load.offset_nm"],
      amplitude_nm: v["load.amplitude_nm"],
      frequency_hz: v["load.frequency_hz"],
      start_s: v["load.start_s"],
    };
  return { type: "table", points: v["load.points"] };
}

export async function renderKind(root, page, query = new URLSearchParams()) {
  const p = PAGES[page];
  const meta = await api.meta();
  const available = meta.run_kinds.includes(p.kind);
  const view = (window.kindView = { page, kind: p.kind, available, runId: null, status: null });
  let form = null;
  const f = () => ({
    num: (k) => {
      const w = form?.byPath.get(k);
      return w && !w.hidden ? Number(w._input.value) : NaN;
    },
    val: (k) => (form ? form.values()[k] : []),
  });
  const previewSoon = debounce(() => drawPreview(), 150);
  form = buildForm(await withSchema(p.kind, p.specs(f)), { onChange: () => previewSoon() });
  const msg = el("div", { class: "form-error", role: "alert" });
  const runBtn = available ? el("button", { class: "btn primary", type: "submit", id: "kind-run", text: `Run ${p.kind}` }) : null;
  const action = available
    ? runBtn
    : el(
        "div",
        { class: "notice", id: "kind-unavailable", role: "status" },
        el("strong", { text: "Not available on this server yet. " }),
        `This server (v${meta.version}) does not offer the "${p.kind}" run kind; it offers: ${meta.run_kinds.join(", ")}. The form is shown so you can prepare the run; nothing is submitted.`,
      );
  const formEl = el(
    "form",
    { class: "panel kind-form", novalidate: true },
    el("h2", { text: "Configuration" }),
    form.node,
    form.formError,
    msg,
    el("div", { class: "btn-row" }, action),
  );
  const previewBox = el("div", { class: "chart", id: p.preview === "load" ? "load-preview" : "chirp-preview" });
  const previewNote = el("p", { class: "muted small" });
  const recent = el("div", { id: "kind-recent" });
  // progress + results
  const prog = progressBar();
  prog.node.id = "kind-progress";
  const cancelBtn = el("button", { class: "btn danger", type: "button", id: "kind-cancel", text: "Cancel run" });
  const runInfo = el("div", { class: "run-info", id: "kind-run-info" });
  const progressPanel = el(
    "section",
    { class: "panel", id: "kind-progress-panel", hidden: true },
    el("div", { class: "progress-head" }, el("h2", { text: "Run" }), runInfo, el("div", { class: "btn-row" }, cancelBtn)),
    prog.node,
  );
  const results = el("div", { id: "kind-results" });

  const previewTitle = p.preview === "load" ? "Load profile preview" : "Excitation preview (Eq. 18)";
  root.append(
    el(
      "div",
      { class: "page-head" },
      el("h1", { text: p.title }),
      el("span", {
        class: `badge ${available ? "st-succeeded" : "st-queued"}`,
        text: available ? "available" : "not available yet",
      }),
    ),
    el("p", { class: "intro", text: p.intro }),
    el(
      "div",
      { class: "kind-layout" },
      formEl,
      el(
        "div",
        { class: "kind-side" },
        p.preview ? el("section", { class: "panel" }, el("h2", { text: previewTitle }), previewBox, previewNote) : null,
        el("section", { class: "panel" }, el("h2", { text: `Recent ${p.kind} runs` }), recent),
      ),
    ),
    progressPanel,
    results,
  );

  // The preview is the run's own input signal, computed by the server from the form's document
  // (engine_core.previews): the same chirp, load profile and automatic amplitude the run will use.
  let previewSeq = 0;
  async function drawPreview() {
    if (!p.preview) return;
    const seq = ++previewSeq;
    const v = form.values();
    const channel = p.preview === "load" ? "load_torque_nm" : "throttle_cmd_deg";
    let t = [],
      y = [],
      got = null;
    // only a form that passes its own checks is sent: the preview must not answer a half-typed value with a 422
    const valid = !form.visible().some((w) => validateField(w));
    try {
      if (valid) got = await api.preview({ kind: p.kind, ...p.build(v) });
      t = got.time_s;
      y = got.channels[channel] || [];
    } catch {
      /* an incomplete or invalid form: its fields show why; no preview */
    }
    if (seq !== previewSeq) return; // a newer edit is on its way
    await loadPlotly();
    if (p.preview === "load") {
      await plotChannels(previewBox, {
        title: "Dyno load torque",
        yTitle: "load torque [Nm]",
        series: [{ name: "load torque [Nm]", x: t, y, unit: "Nm" }],
      });
      previewNote.textContent = "Torque the dyno absorbs (positive brakes the engine), as the run will apply it.";
    } else {
      const kind = v["excitation.type"] === "prbs" ? "PRBS" : v["excitation.type"] === "multisine" ? "Multisine" : "Chirp";
      const amp =
        got && got.amplitude_deg !== null
          ? `A = ${fmt(got.amplitude_deg, 2)} deg${got.automatic_amplitude ? " (automatic)" : ""}`
          : "";
      await plotChannels(previewBox, {
        title: `${kind} throttle excitation (estimation record)`,
        yTitle: "throttle [deg]",
        series: [{ name: amp ? `u(t), ${amp}` : "u(t)", x: t, y, unit: "deg" }],
      });
      previewNote.textContent =
        kind === "Chirp"
          ? "u(t) = A·cos(ω₁t + (ω₂−ω₁)t²/(2N)) + offset (Eq. 18), ω = 2πf; the held-out chirp sweeps the same band downwards."
          : `${kind} excitation as the run will apply it (from its seed); the held-out records are a down-chirp and steps.`;
    }
    view.previewPoints = t.length;
  }
  drawPreview();

  // ---- running ----
  let disposed = false,
    pollTimer = null;
  async function track(id) {
    view.runId = id;
    progressPanel.hidden = false;
    results.replaceChildren();
    if (runBtn) runBtn.disabled = true;
    cancelBtn.hidden = false;
    cancelBtn.disabled = false;
    const started = Date.now();
    const tick = async () => {
      if (disposed) return;
      let r;
      try {
        r = await api.getRun(id);
      } catch (e) {
        runInfo.replaceChildren(el("span", { class: "form-error", text: humanize(e) }));
        if (runBtn) runBtn.disabled = false;
        return;
      }
      view.status = r.status;
      setStatus({ run: id.slice(0, 8), status: r.status });
      runInfo.replaceChildren(
        el("a", { href: `#/runs/${id}`, text: r.label || id.slice(0, 8) }),
        " ",
        statusBadge(r.status),
        warningBadge(r) ?? "",
        el("span", {
          class: "muted",
          text: ACTIVE.includes(r.status)
            ? ` · ${((Date.now() - started) / 1000).toFixed(1)} s`
            : r.wall_duration_s != null
              ? ` · ${fmt(r.wall_duration_s, 2)} s wall time`
              : "",
        }),
      );
      if (ACTIVE.includes(r.status)) {
        prog.set(
          r.progress,
          `${(100 * (r.progress || 0)).toFixed(0)} % ${r.status === "queued" ? "queued" : r.progress_message || ""}`,
        );
        pollTimer = setTimeout(tick, 400);
        return;
      }
      prog.set(
        r.status === "succeeded" ? 1 : r.progress,
        r.has_warnings
          ? "succeeded with warnings: see the design warnings below"
          : `${r.status}${r.reason ? ` · ${r.reason}` : ""}`,
      );
      // a config error found while running ("model_ids: the models come from ...") goes next to its field too
      const cfgErr = r.status === "failed" && /^([A-Za-z_][\w.]*): (.+)$/s.exec(r.reason || "");
      if (cfgErr && form.visible().some((w) => w._spec.path === cfgErr[1].split(".")[0] || w._spec.path === cfgErr[1]))
        form.showApiError({ field: cfgErr[1], message: cfgErr[2] });
      cancelBtn.hidden = true;
      if (runBtn) runBtn.disabled = false;
      await renderStudy(results, r);
      if (r.status === "succeeded" && !disposed) listRecent();
    };
    await tick();
  }
  cancelBtn.addEventListener("click", async () => {
    if (!view.runId) return;
    cancelBtn.disabled = true;
    try {
      await api.cancelRun(view.runId);
      toast("Cancelling…");
    } catch (e) {
      toast(humanize(e), "bad");
      cancelBtn.disabled = false;
    }
  });

  formEl.addEventListener("submit", async (e) => {
    e.preventDefault();
    if (!available || (runBtn && runBtn.disabled)) return;
    msg.textContent = "";
    if (!form.validate()) return;
    let created;
    try {
      created = await api.createRun({ kind: p.kind, ...p.build(form.values()) });
    } catch (err) {
      if (err.field) form.showApiError(err);
      else msg.textContent = humanize(err);
      return;
    }
    history.replaceState(null, "", `#/${page}?run=${created.id}`);
    track(created.id);
  });

  async function listRecent() {
    try {
      const list = await api.listRuns({ kind: p.kind, limit: 8, sort: "-created_at" });
      recent.replaceChildren(
        list.items.length
          ? el(
              "ul",
              { class: "run-list" },
              list.items.map((r) =>
                el(
                  "li",
                  {},
                  el("a", {
                    href: `#/${page}?run=${r.id}`,
                    text: r.label || r.id.slice(0, 8),
                    title: "Show the results on this page",
                  }),
                  " ",
                  statusBadge(r.status),
                  warningBadge(r),
                  el("span", { class: "muted", text: ` ${fmtDate(r.created_at)}` }),
                  " ",
                  el("a", { class: "small", href: `#/runs/${r.id}`, text: "run view" }),
                ),
              ),
            )
          : el("p", {
              class: "muted",
              text: available ? "No runs yet." : "No runs of this kind (the server cannot run them yet).",
            }),
      );
    } catch (e) {
      recent.replaceChildren(
        el("p", { class: "muted", text: available ? humanize(e) : "No runs of this kind (the server cannot run them yet)." }),
      );
    }
  }
  listRecent();
  if (p.mount) p.mount(form, query);
  const shown = query.get("run");
  if (shown) track(shown);
  return () => {
    disposed = true;
    clearTimeout(pollTimer);
  };
}
