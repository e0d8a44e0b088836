// Field specs and config builders for the run forms (paths are the run config's dotted paths,
// so a server 422 naming e.g. "throttle.end_hz" lands next to that input).

const NYQ = 500;
const isT = (...types) => (v) => types.includes(v["throttle.type"]);
const isExc = isT("chirp", "multisine", "prbs");
const loadIs = (...types) => (v) => v["dyno.mode"] === "torque" && types.includes(v["dyno.load.type"]);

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
    return bad ? `${bad[1]} ${unit} at ${bad[0]} s is out of range: values must be between ${lo} and ${hi} ${unit}, times ≥ 0 s` : "";
  } catch (e) { return e.message; }
};

export function batchSpecs() {
  return [
    { path: "label", label: "Label", type: "text", value: "", maxLength: 200, placeholder: "e.g. chirp 0.1–10 Hz at 2000 rpm" },
    { path: "duration_s", label: "Duration", unit: "s", type: "number", min: 0, minExclusive: true, max: 600, value: 10, step: 1 },
    { path: "initial.speed_rpm", label: "Initial speed", unit: "rpm", type: "number", min: 100, max: 8000, value: 2000, step: 50 },
    { path: "initial.throttle_deg", label: "Initial throttle", unit: "deg", type: "number", min: 0, max: 90, value: 5, step: 0.5 },
    { path: "dyno.mode", label: "Dyno mode", type: "select", value: "speed", options: [["speed", "Speed control"], ["torque", "Torque (load) control"], ["off", "Off (no load)"]] },
    { path: "dyno.setpoint_rpm", label: "Speed setpoint", unit: "rpm", type: "number", min: 0, max: 8000, value: 2000, step: 50, show: (v) => v["dyno.mode"] === "speed" },
    { path: "dyno.ramp_rate_rpm_per_s", label: "Setpoint ramp", unit: "rpm/s", type: "number", min: 0, max: 100000, value: 0, help: "0 = step", show: (v) => v["dyno.mode"] === "speed" },
    { path: "dyno.load.type", label: "Load profile", type: "select", value: "constant", options: [["constant", "Constant"], ["ramp", "Ramp"], ["steps", "Steps"], ["sine", "Sine"]], show: (v) => v["dyno.mode"] === "torque" },
    { path: "dyno.load.torque_nm", label: "Load torque", unit: "Nm", type: "number", min: -300, max: 300, value: 20, show: loadIs("constant") },
    { path: "dyno.load.start_nm", label: "Load start", unit: "Nm", type: "number", min: -300, max: 300, value: 10, show: loadIs("ramp") },
    { path: "dyno.load.end_nm", label: "Load end", unit: "Nm", type: "number", min: -300, max: 300, value: 70, show: loadIs("ramp") },
    { path: "dyno.load.start_s", label: "Ramp start", unit: "s", type: "number", min: 0, max: 86400, value: 2, show: loadIs("ramp", "sine") },
    { path: "dyno.load.end_s", label: "Ramp end", unit: "s", type: "number", min: 0, max: 86400, value: 8, show: loadIs("ramp"),
      check: (v) => { const s = Number(document.querySelector('[data-field="dyno.load.start_s"] input')?.value); return Number.isFinite(s) && v <= s ? "must be later than the ramp start" : ""; } },
    { path: "dyno.load.initial_nm", label: "Initial load", unit: "Nm", type: "number", min: -300, max: 300, value: 10, show: loadIs("steps") },
    { path: "dyno.load.steps", label: "Load steps (time:torque; …)", unit: "s:Nm", type: "text", value: "2:30; 5:50", check: pairsCheck(-300, 300, "Nm"), show: loadIs("steps") },
    { path: "dyno.load.offset_nm", label: "Sine offset", unit: "Nm", type: "number", min: -300, max: 300, value: 40, show: loadIs("sine") },
    { path: "dyno.load.amplitude_nm", label: "Sine amplitude", unit: "Nm", type: "number", min: 0, max: 150, value: 10, show: loadIs("sine") },
    { path: "dyno.load.frequency_hz", label: "Sine frequency", unit: "Hz", type: "number", min: 0, minExclusive: true, max: NYQ, value: 0.2, show: loadIs("sine") },
    { path: "throttle.type", label: "Throttle signal", type: "select", value: "chirp",
      options: [["constant", "Constant"], ["steps", "Steps"], ["ramp", "Ramp"], ["chirp", "Chirp (Eq. 18)"], ["multisine", "Multisine"], ["prbs", "PRBS"]] },
    { path: "throttle.value_deg", label: "Throttle", unit: "deg", type: "number", min: 0, max: 90, value: 5, show: isT("constant") },
    { path: "throttle.initial_deg", label: "Initial throttle", unit: "deg", type: "number", min: 0, max: 90, value: 5, show: isT("steps") },
    { path: "throttle.steps", label: "Throttle steps (time:deg; …)", unit: "s:deg", type: "text", value: "2:8; 5:12; 8:6", check: pairsCheck(0, 90, "deg"), show: isT("steps") },
    { path: "throttle.start_deg", label: "Ramp start", unit: "deg", type: "number", min: 0, max: 90, value: 5, show: isT("ramp") },
    { path: "throttle.end_deg", label: "Ramp end", unit: "deg", type: "number", min: 0, max: 90, value: 15, show: isT("ramp") },
    { path: "throttle.offset_deg", label: "Offset", unit: "deg", type: "number", min: 0, max: 90, value: 8, show: isExc },
    { path: "throttle.amplitude_deg", label: "Amplitude", unit: "deg", type: "number", min: 0, max: 45, value: 2, show: isExc,
      check: (a) => {
        const raw = document.querySelector('[data-field="throttle.offset_deg"] input')?.value ?? "";
        const o = Number(raw);
        return raw.trim() !== "" && Number.isFinite(o) && (o - a < 0 || o + a > 90) ? `offset ± amplitude spans ${o - a}..${o + a} deg; it must stay within 0–90 deg` : "";
      } },
    { path: "throttle.start_s", label: "Start time", unit: "s", type: "number", min: 0, max: 86400, value: 1, show: isT("ramp", "chirp", "multisine", "prbs") },
    { path: "throttle.end_s", label: "Ramp end time", unit: "s", type: "number", min: 0, max: 86400, value: 6, show: isT("ramp"),
      check: (v) => { const s = Number(document.querySelector('[data-field="throttle.start_s"] input')?.value); return Number.isFinite(s) && v <= s ? "must be later than the start time" : ""; } },
    { path: "throttle.start_hz", label: "Start frequency", unit: "Hz", type: "number", min: 0, minExclusive: true, max: NYQ, value: 0.1, show: isT("chirp") },
    { path: "throttle.end_hz", label: "End frequency", unit: "Hz", type: "number", min: 0, minExclusive: true, max: NYQ, value: 10, show: isT("chirp"), help: "≤ 500 Hz (Nyquist of the 1 kHz loop)" },
    { path: "throttle.duration_s", label: "Sweep duration", unit: "s", type: "number", min: 0, minExclusive: true, max: 3600, value: 8, show: isT("chirp") },
    { path: "throttle.min_hz", label: "Lowest tone", unit: "Hz", type: "number", min: 0, minExclusive: true, max: NYQ, value: 0.1, show: isT("multisine") },
    { path: "throttle.max_hz", label: "Highest tone", unit: "Hz", type: "number", min: 0, minExclusive: true, max: NYQ, value: 10, show: isT("multisine") },
    { path: "throttle.n_tones", label: "Tones", type: "int", min: 1, max: 200, value: 20, show: isT("multisine") },
    { path: "throttle.bit_time_s", label: "Bit time", unit: "s", type: "number", min: 0.002, max: 60, value: 0.05, show: isT("prbs") },
    { path: "throttle.seed", label: "Signal seed", type: "int", min: 0, max: 2147483647, value: 0, show: isT("multisine", "prbs") },
    { path: "seed", label: "Noise seed", type: "int", min: 0, max: 2 ** 53 - 1, value: 0 },
    { path: "noise.speed_noise_rpm", label: "Speed sensor noise", unit: "rpm", type: "number", min: 0, max: 100, value: 0 },
    { path: "limits.overspeed_trip_rpm", label: "Overspeed trip", unit: "rpm", type: "number", min: 0, minExclusive: true, max: 10000, value: 6000, step: 50 },
  ];
}

/** Build the bench config document from the (flat) visible form values. */
export function batchConfig(values) {
  const v = values;
  const t = v["throttle.type"];
  const throttle = { type: t };
  const pick = (keys) => { for (const k of keys) throttle[k] = v[`throttle.${k}`]; };
  if (t === "constant") pick(["value_deg"]);
  if (t === "steps") { pick(["initial_deg"]); throttle.steps = parsePairs(v["throttle.steps"]); }
  if (t === "ramp") pick(["start_deg", "end_deg", "start_s", "end_s"]);
  if (t === "chirp") pick(["offset_deg", "amplitude_deg", "start_s", "start_hz", "end_hz", "duration_s"]);
  if (t === "multisine") pick(["offset_deg", "amplitude_deg", "start_s", "min_hz", "max_hz", "n_tones", "seed"]);
  if (t === "prbs") pick(["offset_deg", "amplitude_deg", "start_s", "bit_time_s", "seed"]);
  const dyno = { mode: v["dyno.mode"] };
  if (dyno.mode === "speed") { dyno.setpoint_rpm = v["dyno.setpoint_rpm"]; dyno.ramp_rate_rpm_per_s = v["dyno.ramp_rate_rpm_per_s"]; }
  else dyno.setpoint_rpm = v["initial.speed_rpm"];
  if (dyno.mode === "torque") {
    const lt = v["dyno.load.type"];
    const load = { type: lt };
    const lp = (keys) => { for (const k of keys) load[k] = v[`dyno.load.${k}`]; };
    if (lt === "constant") lp(["torque_nm"]);
    if (lt === "ramp") lp(["start_nm", "end_nm", "start_s", "end_s"]);
    if (lt === "steps") { lp(["initial_nm"]); load.steps = parsePairs(v["dyno.load.steps"]); }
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
