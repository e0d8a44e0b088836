// Field specs and config builders for the run forms (paths are the run config's dotted paths,
// so a server 422 naming e.g. "throttle.end_hz" lands next to that input).

const isT =
  (...types) =>
  (v) =>
    types.includes(v["throttle.type"]);
const isExc = isT("chirp", "multisine", "prbs");
const loadIs =
  (...types) =>
  (v) =>
    v["dyno.mode"] === "torque" && types.includes(v["dyno.load.type"]);

export function parsePairs(text) {
  const out = [];
  for (const part of String(text || "").split(/[;\n]+/)) {
    const s = part.trim();
    if (!s) continue;
    const m = s.split(/[:,\s]+/).map(Number);
    if (m.length !== 2 || !m.every(Number.isFinite)) throw new Error(`"${s}" is not a "time:value" pair`);
    out.push(m);
  }
  return out;
}
const pairsCheck = (lo, hi, unit) => (text) => {
  try {
    const p = parsePairs(text);
    const bad = p.find(([t, v]) => t < 0 || v < lo || v > hi);
    return bad
      ? `${bad[1]} ${unit} at ${bad[0]} s is out of range: values must be between ${lo} and ${hi} ${unit}, times ≥ 0 s`
      : "";
  } catch (e) {
    return e.message;
  }
};

/**
 * Fields of the batch bench form.  Bounds, defaults, units and tooltips come from the bench run
 * schema (schema.js withSchema); `preset` is where this form starts elsewhere than the schema's
 * default (a chirp, so a first run shows something), `variant` picks a signal type's bounds.
 */
export function batchSpecs() {
  return [
    { path: "label", label: "Label", type: "text", value: "", maxLength: 200, placeholder: "e.g. chirp 0.1–10 Hz at 2000 rpm" },
    { path: "duration_s", label: "Duration", type: "number", step: 1, limit: "max_run_duration_s" },
    { path: "initial.speed_rpm", label: "Initial speed", type: "number", step: 50 },
    { path: "initial.throttle_deg", label: "Initial throttle", type: "number", preset: 5, step: 0.5 },
    {
      path: "dyno.mode",
      label: "Dyno mode",
      type: "select",
      options: [
        ["speed", "Speed control"],
        ["torque", "Torque (load) control"],
        ["off", "Off (no load)"],
      ],
    },
    { path: "dyno.setpoint_rpm", label: "Speed setpoint", type: "number", step: 50, show: (v) => v["dyno.mode"] === "speed" },
    {
      path: "dyno.ramp_rate_rpm_per_s",
      label: "Setpoint ramp",
      type: "number",
      help: "0 = step",
      show: (v) => v["dyno.mode"] === "speed",
    },
    {
      path: "dyno.load.type",
      label: "Load profile",
      type: "select",
      options: [
        ["constant", "Constant"],
        ["ramp", "Ramp"],
        ["steps", "Steps"],
        ["sine", "Sine"],
      ],
      show: (v) => v["dyno.mode"] === "torque",
    },
    { path: "dyno.load.torque_nm", label: "Load torque", type: "number", preset: 20, show: loadIs("constant") },
    { path: "dyno.load.start_nm", label: "Load start", type: "number", show: loadIs("ramp") },
    { path: "dyno.load.end_nm", label: "Load end", type: "number", show: loadIs("ramp") },
    { path: "dyno.load.start_s", label: "Ramp start", type: "number", variant: "ramp", show: loadIs("ramp", "sine") },
    {
      path: "dyno.load.end_s",
      label: "Ramp end",
      type: "number",
      preset: 8,
      variant: "ramp",
      show: loadIs("ramp"),
      check: (v) => {
        const s = Number(document.querySelector('[data-field="dyno.load.start_s"] input')?.value);
        return Number.isFinite(s) && v <= s ? "must be later than the ramp start" : "";
      },
    },
    { path: "dyno.load.initial_nm", label: "Initial load", type: "number", show: loadIs("steps") },
    {
      path: "dyno.load.steps",
      label: "Load steps (time:torque; …)",
      unit: "s:Nm",
      type: "text",
      value: "2:30; 5:50",
      check: pairsCheck(-300, 300, "Nm"),
      show: loadIs("steps"),
    },
    { path: "dyno.load.offset_nm", label: "Sine offset", type: "number", show: loadIs("sine") },
    { path: "dyno.load.amplitude_nm", label: "Sine amplitude", type: "number", show: loadIs("sine") },
    { path: "dyno.load.frequency_hz", label: "Sine frequency", type: "number", show: loadIs("sine") },
    {
      path: "throttle.type",
      label: "Throttle signal",
      type: "select",
      preset: "chirp",
      options: [
        ["constant", "Constant"],
        ["steps", "Steps"],
        ["ramp", "Ramp"],
        ["chirp", "Chirp (Eq. 18)"],
        ["multisine", "Multisine"],
        ["prbs", "PRBS"],
      ],
    },
    { path: "throttle.value_deg", label: "Throttle", type: "number", variant: "constant", show: isT("constant") },
    { path: "throttle.initial_deg", label: "Initial throttle", type: "number", variant: "steps", show: isT("steps") },
    {
      path: "throttle.steps",
      label: "Throttle steps (time:deg; …)",
      unit: "s:deg",
      type: "text",
      value: "2:8; 5:12; 8:6",
      check: pairsCheck(0, 90, "deg"),
      show: isT("steps"),
    },
    { path: "throttle.start_deg", label: "Ramp start", type: "number", preset: 5, variant: "ramp", show: isT("ramp") },
    { path: "throttle.end_deg", label: "Ramp end", type: "number", preset: 15, variant: "ramp", show: isT("ramp") },
    { path: "throttle.offset_deg", label: "Offset", type: "number", preset: 8, variant: "chirp", show: isExc },
    {
      path: "throttle.amplitude_deg",
      label: "Amplitude",
      type: "number",
      preset: 2,
      variant: "chirp",
      show: isExc,
      check: (a) => {
        const raw = document.querySelector('[data-field="throttle.offset_deg"] input')?.value ?? "";
        const o = Number(raw);
        return raw.trim() !== "" && Number.isFinite(o) && (o - a < 0 || o + a > 90)
          ? `offset ± amplitude spans ${o - a}..${o + a} deg; it must stay within 0–90 deg`
          : "";
      },
    },
    {
      path: "throttle.start_s",
      label: "Start time",
      type: "number",
      preset: 1,
      variant: "chirp",
      show: isT("ramp", "chirp", "multisine", "prbs"),
    },
    {
      path: "throttle.end_s",
      label: "Ramp end time",
      type: "number",
      preset: 6,
      variant: "ramp",
      show: isT("ramp"),
      check: (v) => {
        const s = Number(document.querySelector('[data-field="throttle.start_s"] input')?.value);
        return Number.isFinite(s) && v <= s ? "must be later than the start time" : "";
      },
    },
    { path: "throttle.start_hz", label: "Start frequency", type: "number", variant: "chirp", show: isT("chirp") },
    {
      path: "throttle.end_hz",
      label: "End frequency",
      type: "number",
      variant: "chirp",
      show: isT("chirp"),
      help: "below 500 Hz (Nyquist of the 1 kHz loop)",
    },
    { path: "throttle.duration_s", label: "Sweep duration", type: "number", preset: 8, variant: "chirp", show: isT("chirp") },
    { path: "throttle.min_hz", label: "Lowest tone", type: "number", variant: "multisine", show: isT("multisine") },
    { path: "throttle.max_hz", label: "Highest tone", type: "number", variant: "multisine", show: isT("multisine") },
    { path: "throttle.n_tones", label: "Tones", type: "int", variant: "multisine", show: isT("multisine") },
    { path: "throttle.bit_time_s", label: "Bit time", type: "number", variant: "prbs", show: isT("prbs") },
    { path: "throttle.seed", label: "Signal seed", type: "int", variant: "multisine", show: isT("multisine", "prbs") },
    { path: "seed", label: "Noise seed", type: "int" },
    { path: "noise.speed_noise_rpm", label: "Speed sensor noise", type: "number" },
    { path: "limits.overspeed_trip_rpm", label: "Overspeed trip", type: "number", step: 50 },
  ];
}

/** Build the bench config document from the (flat) visible form values. */
export function batchConfig(values) {
  const v = values;
  const t = v["throttle.type"];
  const throttle = { type: t };
  const pick = (keys) => {
    for (const k of keys) throttle[k] = v[`throttle.${k}`];
  };
  if (t === "constant") pick(["value_deg"]);
  if (t === "steps") {
    pick(["initial_deg"]);
    throttle.steps = parsePairs(v["throttle.steps"]);
  }
  if (t === "ramp") pick(["start_deg", "end_deg", "start_s", "end_s"]);
  if (t === "chirp") pick(["offset_deg", "amplitude_deg", "start_s", "start_hz", "end_hz", "duration_s"]);
  if (t === "multisine") pick(["offset_deg", "amplitude_deg", "start_s", "min_hz", "max_hz", "n_tones", "seed"]);
  if (t === "prbs") pick(["offset_deg", "amplitude_deg", "start_s", "bit_time_s", "seed"]);
  const dyno = { mode: v["dyno.mode"] };
  if (dyno.mode === "speed") {
    dyno.setpoint_rpm = v["dyno.setpoint_rpm"];
    dyno.ramp_rate_rpm_per_s = v["dyno.ramp_rate_rpm_per_s"];
  } else dyno.setpoint_rpm = v["initial.speed_rpm"];
  if (dyno.mode === "torque") {
    const lt = v["dyno.load.type"];
    const load = { type: lt };
    const lp = (keys) => {
      for (const k of keys) load[k] = v[`dyno.load.${k}`];
    };
    if (lt === "constant") lp(["torque_nm"]);
    if (lt === "ramp") lp(["start_nm", "end_nm", "start_s", "end_s"]);
    if (lt === "steps") {
      lp(["initial_nm"]);
      load.steps = parsePairs(v["dyno.load.steps"]);
    }
    if (lt === "sine") lp(["offset_nm", "amplitude_nm", "frequency_hz", "start_s"]);
    dyno.load = load;
  }
  const trip = v["limits.overspeed_trip_rpm"];
  return {
    kind: "bench",
    label: v.label,
    seed: v.seed,
    duration_s: v.duration_s,
    initial: { speed_rpm: v["initial.speed_rpm"], throttle_deg: v["initial.throttle_deg"] },
    dyno,
    throttle,
    noise: { speed_noise_rpm: v["noise.speed_noise_rpm"] },
    limits: { overspeed_trip_rpm: trip, overspeed_warning_rpm: Math.min(5500, trip - 100) },
  };
}
