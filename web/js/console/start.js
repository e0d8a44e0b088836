// The start form: the session's set-up (real-time factor, duration, initial point, the dyno's start
// mode, limits), the engine control designed at the start (n/T, T/n), and the line that says which mode
// the session starts in. It builds the POST /runs document; it is locked while a session runs.
import { el, buildForm, field, fieldValue, setFieldError, humanize, nest } from "../ui.js";
import { savedGains } from "../studies.js";

const num = (path, label, unit, min, max, value, extra = {}) => ({
  path,
  label,
  unit,
  type: "number",
  min,
  max,
  value,
  ...extra,
});

function setupSpecs(check) {
  return [
    num("realtime_factor", "Real-time factor", "×", 0.1, 100, 1, { step: 0.1 }),
    num("max_duration_s", "Max. duration", "s", 0, 86400, 600, { minExclusive: true }),
    num("initial.speed_rpm", "Initial speed", "rpm", 100, 8000, 2000, { step: 50 }),
    num("initial.throttle_deg", "Initial throttle", "deg", 0, 90, 5, { step: 0.5 }),
    {
      path: "dyno.mode",
      label: "Start mode",
      type: "select",
      wide: true,
      value: "speed",
      help: "what the dyno does from the first sample; never taken from an earlier session",
      options: [
        ["speed", "Dyno speed control"],
        ["torque", "Dyno torque control (0 Nm)"],
        ["off", "Dyno off (no load)"],
      ],
    },
    num("dyno.setpoint_rpm", "Start speed setpoint", "rpm", 0, 8000, 2000, { step: 50 }),
    num("safe_state.tail_s", "Coast-down tail", "s", 0, 600, 10, { help: "recorded in the safe state after a trip or e-stop" }),
    num("dyno.ramp_rate_rpm_per_s", "Setpoint ramp", "rpm/s", 0, 100000, 0, { help: "0 = step" }),
    num("limits.overspeed_warning_rpm", "Overspeed warning", "rpm", 0, 10000, 5500, { minExclusive: true, step: 50 }),
    num("limits.overspeed_trip_rpm", "Overspeed trip", "rpm", 0, 10000, 6000, { minExclusive: true, step: 50, check }),
    { path: "label", label: "Label", type: "text", value: "", maxLength: 200, placeholder: "optional" },
  ];
}

/** The engine's closed-loop modes (n/T, T/n): their controllers are designed when the session starts. */
function engineControlFields() {
  return {
    speed_controller: field({
      path: "engine_control.speed_controller",
      label: "Engine control",
      type: "select",
      value: "",
      help: "designs the torque PI (n/T) and the speed controller (T/n) at the start, on the stored models below",
      options: [
        ["", "None (throttle position only)"],
        ["fixed_pid", "Speed: fixed PID"],
        ["gain_scheduled", "Speed: gain-scheduled PID"],
        ["gain_scheduled_dob", "Speed: GS PID + DOB"],
        ["tuned", "Speed: GS PID, the tuner's saved gains"],
      ],
    }),
    mode: field({
      path: "engine_control.mode",
      label: "Start engine mode",
      type: "select",
      value: "throttle",
      options: [
        ["throttle", "Throttle position (α)"],
        ["torque", "Engine torque control (n/T)"],
        ["speed", "Engine speed control (T/n)"],
      ],
    }),
    schedule_throttle_deg: field({
      path: "engine_control.schedule_throttle_deg",
      label: "Scheduling points",
      unit: "deg",
      type: "text",
      value: "3, 5, 10",
    }),
    model_ids: field({
      path: "engine_control.model_ids",
      label: "Stored models",
      type: "text",
      value: "",
      placeholder: "SS and TF model ids, comma-separated",
      help: "points without stored models are identified at the start (slow)",
    }),
  };
}

const list = (text) =>
  text
    .split(",")
    .map((x) => x.trim())
    .filter((x) => x !== "");

/** The start document's engine_control, or null. */
function engineControlDoc(ecSetup) {
  const kind = ecSetup.speed_controller._input.value;
  if (!kind) return null;
  const points = list(ecSetup.schedule_throttle_deg._input.value).map(Number);
  const doc = {
    speed_controller: kind,
    mode: ecSetup.mode._input.value,
    schedule_throttle_deg: points,
    fixed_throttle_deg: points.includes(5) ? 5 : points[0],
    model_ids: list(ecSetup.model_ids._input.value),
  };
  if (kind === "tuned") {
    const saved = savedGains();
    doc.gains =
      saved && saved.speed_rpm === 2000
        ? points.filter((a) => saved.points[String(a)]).map((a) => ({ throttle_deg: a, ...saved.points[String(a)] }))
        : [];
  }
  return doc;
}

/**
 * The session set-up. Returns `node` (the collapsible set-up), `startMode` (the start-mode line),
 * `config()` (the POST /runs document, or null when a field is invalid), `showError(e)` (an ApiError
 * shown at its field; false when none of these fields is meant); at a session's end it goes back to speed control.
 */
export function startForm(store) {
  const setup = buildForm(
    setupSpecs((v) =>
      v <= fieldValue(setup.byPath.get("limits.overspeed_warning_rpm")) ? "must be above the warning threshold" : "",
    ),
  );
  const startMode = el("div", { class: "muted small", id: "start-mode" });
  const describeStart = () => {
    const m = fieldValue(setup.byPath.get("dyno.mode"));
    startMode.textContent = `Starts in: ${m === "speed" ? `dyno speed control at ${fieldValue(setup.byPath.get("dyno.setpoint_rpm"))} rpm` : m === "torque" ? "dyno torque control, 0 Nm load" : "dyno off, no load"}`;
  };
  setup.byPath.get("dyno.mode")._input.addEventListener("change", describeStart);
  setup.byPath.get("dyno.setpoint_rpm")._input.addEventListener("input", describeStart);
  describeStart();
  const ecSetup = engineControlFields();
  const ecBox = el("div", { id: "engine-control-setup" }, ...Object.values(ecSetup));
  const showEcSetup = () => {
    const on = ecSetup.speed_controller._input.value !== "";
    for (const [k, f] of Object.entries(ecSetup)) if (k !== "speed_controller") f.hidden = !on;
  };
  ecSetup.speed_controller._input.addEventListener("change", showEcSetup);
  showEcSetup();
  const node = el(
    "details",
    { class: "setup", id: "session-setup", open: true },
    el("summary", { text: "Session setup" }),
    setup.node,
    ecBox,
    setup.formError,
  );
  store.subscribe("ending", () => {
    // the next session starts in the mode its setup shows, speed control unless chosen otherwise
    setup.byPath.get("dyno.mode")._input.value = "speed";
    describeStart();
  });
  store.subscribe("buttons", () => {
    for (const f of [...setup.fields, ...Object.values(ecSetup)]) f._input.disabled = store.st.running;
    const det = document.getElementById("session-setup");
    if (det) det.open = !store.st.running; // while running, the operator controls need the room
  });
  return {
    node,
    startMode,
    config() {
      if (!setup.validate()) return null;
      const cfg = nest(setup.values());
      cfg.kind = "live";
      Object.values(ecSetup).forEach((f) => setFieldError(f, ""));
      const ec = engineControlDoc(ecSetup);
      if (ec) cfg.engine_control = ec;
      return cfg;
    },
    /** An ApiError at one of the set-up's fields: shown there (true), or not one of them (false). */
    showError(e) {
      if (e.field.startsWith("engine_control")) {
        const key = Object.keys(ecSetup).find(
          (k) => e.field === `engine_control.${k}` || e.field.startsWith(`engine_control.${k}.`),
        );
        setFieldError(ecSetup[key] || ecSetup.speed_controller, humanize(e));
        return true;
      }
      return setup.showApiError(e);
    },
  };
}
