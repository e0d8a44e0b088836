// Identify / Validate / Cruise / Paper: forms for run kinds the server may not offer yet.
// When GET /api/meta does not list the kind, the page says so instead of offering a Run button.
import { api } from "./api.js";
import { el, fmt, fmtDate, buildForm, humanize, statusBadge, nest } from "./ui.js";
import { plotChannels, loadPlotly } from "./charts.js";

const NYQ = 500;

/** Eq. 18: u(t) = A cos(w1 t + (w2 − w1) t² / (2N)) + offset, with w = 2πf [rad/s] and N the sweep length [s]. */
export function chirp({ amplitude_deg: A, offset_deg: off, start_hz: f1, end_hz: f2, duration_s: N }, n = 4000) {
  const w1 = 2 * Math.PI * f1, w2 = 2 * Math.PI * f2;
  const t = [], u = [];
  const pts = Math.max(2, Math.min(n, Math.ceil(N * f2 * 40)));
  for (let k = 0; k < pts; k++) {
    const tk = (N * k) / (pts - 1);
    t.push(tk);
    u.push(A * Math.cos(w1 * tk + ((w2 - w1) * tk * tk) / (2 * N)) + off);
  }
  return { t, u };
}

const PAGES = {
  identify: {
    kind: "identification", title: "Identify",
    intro: "Closed-loop identification (paper §3–4): the dyno holds the operating speed while the throttle is excited around its operating point (chirp, Eq. 18; multisine or PRBS); the selected estimators fit throttle → torque models, validated on held-out chirp/step records.",
    specs: [
      { path: "label", label: "Label", type: "text", value: "", maxLength: 200, placeholder: "optional" },
      { path: "speed_rpm", label: "Operating speed", unit: "rpm", type: "number", min: 800, max: 3500, value: 2000, step: 50 },
      { path: "throttle_deg", label: "Operating throttle (offset)", unit: "deg", type: "number", min: 1, max: 30, value: 5, step: 0.5 },
      { path: "excitation.type", label: "Excitation", type: "select", value: "chirp", options: [["chirp", "Chirp (Eq. 18)"], ["multisine", "Multisine"], ["prbs", "PRBS"]] },
      { path: "excitation.amplitude_deg", label: "Amplitude A", unit: "deg", type: "number", min: 0, minExclusive: true, max: 10, value: "", optional: true, step: 0.1, help: "empty = automatic (≈ ±12 Nm torque swing)" },
      { path: "excitation.start_hz", label: "Start frequency f₁", unit: "Hz", type: "number", min: 0, minExclusive: true, max: NYQ, value: 0.1, step: 0.1, show: (v) => v["excitation.type"] === "chirp" },
      { path: "excitation.end_hz", label: "End frequency f₂", unit: "Hz", type: "number", min: 0, minExclusive: true, max: NYQ, value: 10, step: 0.5,
        help: "must stay below 0.4 × decimation rate", check: (f2) => {
          const q = (k) => Number(document.querySelector(`[data-field="${k}"] input`)?.value);
          const f1 = q("excitation.start_hz"), dec = q("decimate_to_hz");
          if (Number.isFinite(f1) && f2 <= f1) return "must exceed the start frequency";
          if (Number.isFinite(dec) && f2 >= 0.4 * dec) return `must stay below 0.4 × decimation rate = ${(0.4 * dec).toFixed(3).replace(/\.?0+$/, "")} Hz`;
          return "";
        } },
      { path: "excitation.duration_s", label: "Record length N", unit: "s", type: "number", min: 2, max: 600, value: 20, step: 1 },
      { path: "excitation.n_tones", label: "Tones", type: "int", min: 1, max: 200, value: 30, show: (v) => v["excitation.type"] === "multisine" },
      { path: "excitation.bit_time_s", label: "PRBS bit time", unit: "s", type: "number", min: 0.002, max: 10, value: 0.05, show: (v) => v["excitation.type"] === "prbs" },
      { path: "methods", label: "Estimators", type: "checks", value: ["ss", "narx", "hw", "tf"],
        options: [["ss", "State space (N4SID)"], ["narx", "NARX"], ["hw", "Hammerstein–Wiener"], ["tf", "Transfer function"]], check: (v) => (v.length ? "" : "choose at least one estimator") },
      { path: "validation", label: "Validation records", type: "checks", value: ["chirp", "steps"], options: [["chirp", "Chirp"], ["steps", "Steps"]] },
      { path: "output", label: "Torque output", type: "select", value: "reconstructed", options: [["reconstructed", "Reconstructed (dyno + inertia)"], ["flange", "Flange sensor"]] },
      { path: "ss_order", label: "State-space order", type: "int", min: 1, max: 8, value: 2 },
      { path: "decimate_to_hz", label: "Decimate to", unit: "Hz", type: "number", min: 20, max: 1000, value: 50 },
      { path: "filter_cutoff_hz", label: "Filter cutoff", unit: "Hz", type: "number", min: 0, minExclusive: true, max: 100, value: 15 },
      { path: "filter_order", label: "Filter order", type: "int", min: 1, max: 8, value: 2 },
      { path: "excitation.seed", label: "Excitation seed", type: "int", min: 0, max: 2147483647, value: 0 },
      { path: "seed", label: "Noise seed", type: "int", min: 0, max: 2 ** 53 - 1, value: 0 },
    ],
    build: (v) => {
      const doc = nest(Object.fromEntries(Object.entries(v).filter(([, x]) => x !== null)));
      return doc;
    },
    preview: true,
  },
  validate: {
    kind: "validation", title: "Validate",
    intro: "Validates an identified model against a fresh bench run: free-run simulation (fit %) and k-step-ahead prediction, with residual tests.",
    specs: [
      { path: "label", label: "Label", type: "text", value: "", maxLength: 200, placeholder: "optional" },
      { path: "model_id", label: "Model", type: "select", value: "", options: [["", "— choose an identified model —"]], check: (v) => (v ? "" : "choose a model") },
      { path: "excitation.type", label: "Validation signal", type: "select", value: "multisine", options: [["multisine", "Multisine"], ["prbs", "PRBS"], ["chirp", "Chirp"], ["steps", "Steps"]] },
      { path: "excitation.offset_deg", label: "Throttle offset", unit: "deg", type: "number", min: 0, max: 90, value: 8 },
      { path: "excitation.amplitude_deg", label: "Amplitude", unit: "deg", type: "number", min: 0, max: 45, value: 2 },
      { path: "duration_s", label: "Duration", unit: "s", type: "number", min: 0, minExclusive: true, max: 600, value: 30 },
      { path: "horizon", label: "Prediction horizon k", unit: "samples", type: "int", min: 1, max: 10000, value: 10 },
      { path: "seed", label: "Seed", type: "int", min: 0, max: 2 ** 53 - 1, value: 1 },
    ],
    build: (v) => nest(v),
    models: true,
  },
  cruise: {
    kind: "cruise", title: "Cruise",
    intro: "Speed (cruise) control of the engine with the dyno as the road load: PID with gain scheduling and an optional disturbance observer, under load steps.",
    specs: [
      { path: "label", label: "Label", type: "text", value: "", maxLength: 200, placeholder: "optional" },
      { path: "duration_s", label: "Duration", unit: "s", type: "number", min: 0, minExclusive: true, max: 600, value: 30 },
      { path: "target_speed_rpm", label: "Target speed", unit: "rpm", type: "number", min: 500, max: 7000, value: 2500, step: 50 },
      { path: "controller", label: "Controller", type: "select", value: "gain_schedule", options: [["pid", "PID (fixed gains)"], ["gain_schedule", "Gain-scheduled PID"]] },
      { path: "disturbance_observer", label: "Disturbance observer", type: "select", value: "on", options: [["on", "On"], ["off", "Off"]] },
      { path: "load.initial_nm", label: "Initial road load", unit: "Nm", type: "number", min: -300, max: 300, value: 20 },
      { path: "load.step_nm", label: "Load step", unit: "Nm", type: "number", min: -300, max: 300, value: 30 },
      { path: "load.step_time_s", label: "Load step time", unit: "s", type: "number", min: 0, max: 600, value: 10 },
      { path: "seed", label: "Seed", type: "int", min: 0, max: 2 ** 53 - 1, value: 0 },
    ],
    build: (v) => ({ ...nest(v), disturbance_observer: v.disturbance_observer === "on" }),
  },
  paper: {
    kind: "paper", title: "Paper",
    intro: "Reproduces the paper's studies end to end (identification, validation, torque loop, cruise) and reports their figures of merit.",
    specs: [
      { path: "label", label: "Label", type: "text", value: "", maxLength: 200, placeholder: "optional" },
      { path: "study", label: "Study", type: "select", value: "all", options: [["all", "All studies"], ["identification", "Identification (Sec. 4)"], ["validation", "Validation"], ["torque_loop", "Torque loop"], ["cruise", "Cruise control"]] },
      { path: "seed", label: "Seed", type: "int", min: 0, max: 2 ** 53 - 1, value: 0 },
    ],
    build: (v) => nest(v),
  },
};

export async function renderKind(root, page) {
  const p = PAGES[page];
  const meta = await api.meta();
  const available = meta.run_kinds.includes(p.kind);
  window.kindView = { page, kind: p.kind, available };
  const form = buildForm(p.specs, { onChange: () => p.preview && drawPreview() });
  const msg = el("div", { class: "form-error", role: "alert" });
  const action = available
    ? el("button", { class: "btn primary", type: "submit", id: "kind-run", text: `Run ${p.kind}` })
    : el("div", { class: "notice", id: "kind-unavailable", role: "status" },
      el("strong", { text: "Not available on this server yet. " }),
      `This server (v${meta.version}) does not offer the "${p.kind}" run kind; it offers: ${meta.run_kinds.join(", ")}. The form is shown so you can prepare the run; nothing is submitted.`);
  const formEl = el("form", { class: "panel kind-form", novalidate: true },
    el("h2", { text: "Configuration" }), form.node, form.formError, msg, el("div", { class: "btn-row" }, action));
  const previewBox = el("div", { class: "chart", id: "chirp-preview" });
  const results = el("div", { id: "kind-results" });
  root.append(el("div", { class: "page-head" }, el("h1", { text: p.title }), el("span", { class: `badge ${available ? "st-succeeded" : "st-queued"}`, text: available ? "available" : "not available yet" })),
    el("p", { class: "intro", text: p.intro }),
    el("div", { class: "kind-layout" }, formEl,
      el("div", { class: "kind-side" },
        p.preview ? el("section", { class: "panel" }, el("h2", { text: "Excitation preview (Eq. 18)" }), previewBox,
          el("p", { class: "muted small", text: "u(t) = A·cos(ω₁t + (ω₂−ω₁)t²/(2N)) + offset, ω = 2πf, computed in the browser." })) : null,
        el("section", { class: "panel" }, el("h2", { text: `Recent ${p.kind} runs` }), results))));

  async function drawPreview() {
    if (!p.preview) return;
    const v = form.values();
    const off = v.throttle_deg;
    // automatic amplitude: about ±12 Nm from the static gain (≈13 Nm/deg at 3-5 deg, ≈5 Nm/deg at 10 deg)
    const gain = off <= 5 ? 13 : off >= 10 ? 5 : 13 - (8 * (off - 5)) / 5;
    const auto = v["excitation.amplitude_deg"] === null;
    const prm = { amplitude_deg: auto ? Math.min(10, 12 / gain) : v["excitation.amplitude_deg"], offset_deg: off, start_hz: v["excitation.start_hz"], end_hz: v["excitation.end_hz"], duration_s: v["excitation.duration_s"] };
    if (v["excitation.type"] !== "chirp") { previewBox.hidden = true; return; }
    previewBox.hidden = false;
    const ok = Object.values(prm).every(Number.isFinite) && prm.duration_s > 0 && prm.duration_s <= 600 && prm.end_hz > 0 && prm.end_hz <= NYQ && prm.start_hz > 0;
    await loadPlotly();
    const { t, u } = ok ? chirp(prm) : { t: [], u: [] };
    await plotChannels(previewBox, { title: "Chirp throttle excitation", yTitle: "throttle [deg]", series: [{ name: auto ? "u(t) [deg], A automatic (approx.)" : "u(t) [deg]", x: t, y: u, unit: "deg" }] });
    window.kindView.previewPoints = t.length;
  }
  drawPreview();

  if (p.models) {
    try {
      const models = await api.listModels({ limit: 100 });
      const sel = form.byPath.get("model_id")._input;
      for (const m of models.items) sel.append(el("option", { value: m.id, text: `${m.name} · ${m.id.slice(0, 8)} · ${fmtDate(m.created_at)}` }));
      if (!models.items.length) sel.append(el("option", { value: "", disabled: true, text: "(no identified models yet)" }));
    } catch { /* listed as empty */ }
  }

  formEl.addEventListener("submit", async (e) => {
    e.preventDefault();
    if (!available) return;
    msg.textContent = "";
    if (!form.validate()) return;
    try {
      const created = await api.createRun({ kind: p.kind, ...p.build(form.values()) });
      location.hash = `#/runs/${created.id}`;
    } catch (err) { if (err.field) form.showApiError(err); else msg.textContent = humanize(err); }
  });

  try {
    const list = await api.listRuns({ kind: p.kind, limit: 10, sort: "-created_at" });
    results.append(list.items.length
      ? el("ul", { class: "run-list" }, list.items.map((r) => el("li", {}, el("a", { href: `#/runs/${r.id}`, text: r.label || r.id.slice(0, 8) }), " ", statusBadge(r.status), el("span", { class: "muted", text: ` ${fmtDate(r.created_at)}` }))))
      : el("p", { class: "muted", text: available ? "No runs yet." : "No runs of this kind (the server cannot run them yet)." }));
  } catch (e) {
    results.append(el("p", { class: "muted", text: available ? humanize(e) : "No runs of this kind (the server cannot run them yet)." }));
  }
  return null;
}
