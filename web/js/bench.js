// Bench: the live console (session, e-stop, dyno, throttle, strip charts) and the batch bench-run form.
import { api, openStream, ApiError } from "./api.js";
import {
  el,
  $,
  fmt,
  ackText,
  ackTitle,
  fmtDate,
  buildForm,
  field,
  fieldValue,
  validateField,
  setFieldError,
  humanize,
  nest,
  toast,
} from "./ui.js";
import { loadPlotly, units } from "./charts.js";
import { LiveBuffer } from "./livebuffer.js";
import { LiveChart } from "./livechart.js";
import {
  loadLayout,
  saveLayout,
  clearLayout,
  channelSelect,
  channelChecks,
  windowSelect,
  MAX_TILES,
  MAX_CHARTS,
} from "./livelayout.js";
import { setStatus } from "./app.js";
import { batchSpecs, batchConfig } from "./forms.js";
import { held, sessionEnding } from "./session.js";
import { withSchema } from "./schema.js";
import { savedGains } from "./studies.js";

const MODE_BY_CODE = { 0: "off", 1: "speed", 2: "torque" };
/** Chart redraw tick [ms] and the longest a tick may draw for [ms] (more charts wait for the next tick). */
const FLUSH_MS = 100,
  FRAME_BUDGET_MS = 40;
/** Decimals a readout tile shows, by unit. */
const DECIMALS = { rpm: 0, Nm: 1, deg: 2, A: 1, V: 1, kPa: 1 };
/** The bench's mode pairs, "dyno/engine" -> name (engine_core.config.MODE_PAIRS). */
const MODE_PAIRS = {
  "speed/throttle": "n/α",
  "torque/throttle": "T/α",
  "off/throttle": "off/α",
  "speed/torque": "n/T",
  "torque/speed": "T/n",
};
/** The dyno mode each closed-loop engine mode pairs with. */
const DYNO_FOR_ENGINE = { torque: "speed", speed: "torque" };

export async function renderBench(root, { tab }) {
  const tabs = el(
    "div",
    { class: "tabs", role: "tablist" },
    el("a", {
      href: "#/bench/live",
      role: "tab",
      class: tab === "live" ? "active" : "",
      "aria-selected": String(tab === "live"),
      text: "Live console",
    }),
    el("a", {
      href: "#/bench/batch",
      role: "tab",
      class: tab === "batch" ? "active" : "",
      "aria-selected": String(tab === "batch"),
      text: "Batch run",
    }),
  );
  root.append(el("div", { class: "page-head" }, el("h1", { text: "Bench" }), tabs));
  return tab === "batch" ? renderBatch(root) : renderLive(root);
}

// ---------------------------------------------------------------------------------------
function renderLive(root) {
  const stats = (window.stats = { frames: 0, points: 0, speed: null, runId: null, status: "idle", dropped: 0, events: [] });
  const st = {
    runId: null,
    token: null,
    stream: null,
    stateTimer: null,
    running: false,
    tripped: false,
    warn: false,
    limits: null,
    mode: null,
    rtf: null,
    reconnects: 0,
    lastT: null,
    lastSpeed: null,
    lastDynoTorque: null,
  };

  // ---- setup (session config) ----
  const setup = buildForm([
    { path: "realtime_factor", label: "Real-time factor", unit: "×", type: "number", min: 0.1, max: 100, value: 1, step: 0.1 },
    {
      path: "max_duration_s",
      label: "Max. duration",
      unit: "s",
      type: "number",
      min: 0,
      minExclusive: true,
      max: 86400,
      value: 600,
    },
    {
      path: "initial.speed_rpm",
      label: "Initial speed",
      unit: "rpm",
      type: "number",
      min: 100,
      max: 8000,
      value: 2000,
      step: 50,
    },
    {
      path: "initial.throttle_deg",
      label: "Initial throttle",
      unit: "deg",
      type: "number",
      min: 0,
      max: 90,
      value: 5,
      step: 0.5,
    },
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
    {
      path: "dyno.setpoint_rpm",
      label: "Start speed setpoint",
      unit: "rpm",
      type: "number",
      min: 0,
      max: 8000,
      value: 2000,
      step: 50,
    },
    {
      path: "safe_state.tail_s",
      label: "Coast-down tail",
      unit: "s",
      type: "number",
      min: 0,
      max: 600,
      value: 10,
      help: "recorded in the safe state after a trip or e-stop",
    },
    {
      path: "dyno.ramp_rate_rpm_per_s",
      label: "Setpoint ramp",
      unit: "rpm/s",
      type: "number",
      min: 0,
      max: 100000,
      value: 0,
      help: "0 = step",
    },
    {
      path: "limits.overspeed_warning_rpm",
      label: "Overspeed warning",
      unit: "rpm",
      type: "number",
      min: 0,
      minExclusive: true,
      max: 10000,
      value: 5500,
      step: 50,
    },
    {
      path: "limits.overspeed_trip_rpm",
      label: "Overspeed trip",
      unit: "rpm",
      type: "number",
      min: 0,
      minExclusive: true,
      max: 10000,
      value: 6000,
      step: 50,
      check: (v) =>
        v <= fieldValue(setup.byPath.get("limits.overspeed_warning_rpm")) ? "must be above the warning threshold" : "",
    },
    { path: "label", label: "Label", type: "text", value: "", maxLength: 200, placeholder: "optional" },
  ]);
  const startBtn = el("button", {
    class: "btn primary",
    id: "live-start",
    title: "Start a live session (S)",
    text: "Start session",
  });
  const stopBtn = el("button", {
    class: "btn",
    id: "live-stop",
    disabled: true,
    title: "End the session normally (X)",
    text: "Stop",
  });
  const startMode = el("div", { class: "muted small", id: "start-mode" });
  const describeStart = () => {
    const m = fieldValue(setup.byPath.get("dyno.mode"));
    startMode.textContent = `Starts in: ${m === "speed" ? `dyno speed control at ${fieldValue(setup.byPath.get("dyno.setpoint_rpm"))} rpm` : m === "torque" ? "dyno torque control, 0 Nm load" : "dyno off, no load"}`;
  };
  setup.byPath.get("dyno.mode")._input.addEventListener("change", describeStart);
  setup.byPath.get("dyno.setpoint_rpm")._input.addEventListener("input", describeStart);
  describeStart();
  // the engine's closed-loop modes (n/T, T/n): their controllers are designed when the session starts
  const ecSetup = {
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
  const ecBox = el("div", { id: "engine-control-setup" }, ...Object.values(ecSetup));
  const showEcSetup = () => {
    const on = ecSetup.speed_controller._input.value !== "";
    for (const [k, f] of Object.entries(ecSetup)) if (k !== "speed_controller") f.hidden = !on;
  };
  ecSetup.speed_controller._input.addEventListener("change", showEcSetup);
  showEcSetup();
  const list = (text) =>
    text
      .split(",")
      .map((x) => x.trim())
      .filter((x) => x !== "");
  /** The start document's engine_control, or null; an error names the setup field. */
  function engineControlDoc() {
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
  function showEcError(e) {
    const key = Object.keys(ecSetup).find((k) => e.field === `engine_control.${k}` || e.field.startsWith(`engine_control.${k}.`));
    setFieldError(ecSetup[key] || ecSetup.speed_controller, humanize(e));
  }
  const sessionMsg = el("div", { class: "form-error", id: "session-msg", role: "alert" });
  const sessionInfo = el("div", { class: "session-info muted", id: "session-info", text: "No session running." });

  const estop = el(
    "button",
    {
      class: "estop",
      id: "estop",
      disabled: true,
      title: "Emergency stop: throttle closed, fuel cut (Esc)",
      "aria-keyshortcuts": "Escape",
    },
    el("span", { class: "estop-main", text: "EMERGENCY STOP" }),
    el("span", { class: "estop-sub", text: "Esc" }),
  );

  // ---- the server's session state: safe state, reset, alarms ----
  const stateLine = el("div", { class: "session-info", id: "live-state", text: "" });
  const ackBtn = el("button", { class: "btn small", id: "alarm-ack", disabled: true, text: "Acknowledge alarms" });
  const resetBtn = el("button", {
    class: "btn danger",
    id: "live-reset",
    disabled: true,
    title: "Acknowledge the alarms and return from the safe state to running",
    text: "Acknowledge & reset",
  });
  const pauseBtn = el("button", { class: "btn small", id: "live-pause", disabled: true, text: "Pause" });
  const safeBox = el("div", { class: "safe-panel", id: "safe-panel", hidden: true });
  // a live sequence: where it is, and Skip (ends the present step now, no stationary point; the next follows)
  const seqLine = el("div", { class: "session-info", id: "seq-progress" });
  const skipBtn = el("button", {
    class: "btn small",
    id: "live-skip",
    disabled: true,
    title: "End the present sequence step now and go on with the next",
    text: "Skip step",
  });
  const seqBox = el("div", { class: "seq-box", id: "seq-box", hidden: true }, seqLine, el("div", { class: "btn-row" }, skipBtn));
  const statePanel = el("div", {}, stateLine, safeBox, seqBox, el("div", { class: "btn-row" }, ackBtn, pauseBtn));
  const alarmBody = el("tbody");
  const alarmPanel = el(
    "section",
    { class: "panel alarm-panel", id: "alarm-list", "aria-label": "Alarm list" },
    el("h2", { text: "Alarms" }),
    el(
      "table",
      { class: "alarm-tbl wrap-cells", id: "alarm-tbl" },
      el(
        "thead",
        {},
        el(
          "tr",
          {},
          ["Time [s]", "Limit", "Channel", "Level", "Value", "Limit value", "Reaction", "Cleared [s]", "Acknowledged"].map((h) =>
            el("th", { text: h }),
          ),
        ),
      ),
      alarmBody,
    ),
    el("p", { class: "muted small", id: "alarm-empty", text: "No alarms." }),
  );

  // ---- test limits and ramps, editable live by the lease holder (each change is an event) ----
  const limitsBody = el("tbody");
  const limitsMsg = el("div", { class: "form-error", id: "limits-msg", role: "alert" });
  const limitsBox = el(
    "details",
    { class: "setup panel alarm-panel", id: "live-limits" },
    el("summary", { text: "Limits and ramps (live)" }),
    limitsMsg,
    el("div", { id: "ramps-row" }),
    el(
      "table",
      { class: "alarm-tbl limits-tbl" },
      el(
        "thead",
        {},
        el(
          "tr",
          {},
          ["Limit", "Warning", "Trip", "Delay [s]", "Reaction", ""].map((h) => el("th", { text: h })),
        ),
      ),
      limitsBody,
    ),
  );
  let limitsKey = "";
  function renderLimits(ls) {
    const key = JSON.stringify([ls.limits, ls.ramps]);
    if (key === limitsKey || limitsBox.contains(document.activeElement)) return; // never under the operator's cursor
    limitsKey = key;
    limitsBody.replaceChildren(
      ...ls.limits.map((lim) => {
        const num = (v, attrs = {}) => el("input", { type: "number", value: v, step: "any", style: "width: 64px", ...attrs });
        const warn = num(lim.warning),
          trip = num(
            lim.trip,
            lim.rig_limit === null ? {} : { max: lim.rig_limit, title: `rig limit ${lim.rig_limit} ${lim.unit}` },
          );
        const delay = num(lim.delay_s, { min: 0, max: 60 });
        const react = el(
          "select",
          {},
          ["warn", "safe_state", "e_stop"].map((r) => el("option", { value: r, text: r, selected: r === lim.reaction })),
        );
        const apply = el("button", { class: "btn small", text: "Set", id: `limit-set-${lim.name}` });
        apply.addEventListener("click", async () => {
          limitsMsg.textContent = "";
          if (lim.rig_limit !== null && Number(trip.value) > lim.rig_limit) {
            limitsMsg.textContent = `${lim.name} trip: at most the rig limit ${lim.rig_limit} ${lim.unit}`;
            return;
          }
          await liveAction(
            "limits",
            {
              name: lim.name,
              warning: Number(warn.value),
              trip: Number(trip.value),
              delay_s: Number(delay.value),
              reaction: react.value,
            },
            limitsMsg,
          );
        });
        return el(
          "tr",
          { id: `limit-${lim.name}` },
          el("td", { text: `${lim.name} [${lim.unit}]` }),
          el("td", {}, warn),
          el("td", {}, trip),
          el("td", {}, delay),
          el("td", {}, react),
          el("td", {}, apply),
        );
      }),
    );
    const rates = [
      ["speed_rpm_per_s", "speed", "rpm/s"],
      ["torque_nm_per_s", "torque", "Nm/s"],
      ["throttle_deg_per_s", "throttle", "deg/s"],
    ];
    const inputs = rates.map(([k]) =>
      el("input", {
        type: "number",
        min: 0,
        max: 100000,
        step: "any",
        value: ls.ramps[k],
        style: "width: 70px",
        name: `ramp-${k}`,
      }),
    );
    const setRamps = el("button", { class: "btn small", id: "ramps-set", text: "Set ramps" });
    setRamps.addEventListener("click", () =>
      liveAction("ramps", Object.fromEntries(rates.map(([k], i) => [k, Number(inputs[i].value)])), limitsMsg),
    );
    $("#ramps-row", limitsBox).replaceChildren(
      el("div", { class: "muted small", text: "Set-point ramps (0 = step):" }),
      el(
        "div",
        { class: "btn-row" },
        ...rates.flatMap(([, label, unit], i) => [el("span", { class: "small", text: `${label} [${unit}]` }), inputs[i]]),
        setRamps,
      ),
    );
  }

  // ---- operator controls ----
  const mode = field({
    path: "dyno_mode",
    label: "Dyno mode",
    type: "select",
    value: "speed",
    options: [
      ["speed", "Speed control"],
      ["torque", "Torque (load) control"],
      ["off", "Off (no load)"],
    ],
  });
  // each numeric control checks against the server's range at the present operating point (GET /live `ranges`)
  const rangeOf = (name) => () => (st.ranges && st.ranges[name] ? { min: st.ranges[name].min, max: st.ranges[name].max } : {});
  const setpoint = field({
    path: "setpoint_rpm",
    label: "Speed setpoint",
    unit: "rpm",
    type: "number",
    min: 0,
    max: 8000,
    value: 2000,
    step: 50,
    limits: rangeOf("setpoint_rpm"),
  });
  const setpointRange = el("div", { class: "range-note", id: "setpoint-range" });
  setpoint.append(setpointRange);
  const load = field({
    path: "load_torque_nm",
    label: "Load torque",
    unit: "Nm",
    type: "number",
    min: -300,
    max: 300,
    value: 0,
    step: 1,
    limits: rangeOf("load_torque_nm"),
  });
  const loadRange = el("div", { class: "range-note", id: "load-range" });
  load.append(loadRange);
  const thr = field({
    path: "throttle_deg",
    label: "Throttle",
    unit: "deg",
    type: "number",
    min: 0,
    max: 90,
    value: 5,
    step: 0.1,
    limits: rangeOf("throttle_deg"),
  });
  const thrRange = el("div", { class: "range-note", id: "throttle-range" });
  const slider = el("input", {
    type: "range",
    id: "throttle-slider",
    min: 0,
    max: 90,
    step: 0.1,
    value: 5,
    "aria-label": "Throttle slider [deg]",
  });
  const sliderMin = el("span", { class: "muted", text: "0" }),
    sliderMax = el("span", { class: "muted", text: "74°" });
  thr.insertBefore(el("div", { class: "slider-row" }, sliderMin, slider, sliderMax), thr._err);
  thr.append(thrRange);
  thr._input.id = "throttle-input";
  setpoint._input.id = "setpoint-input";
  mode._input.id = "mode-select";
  load._input.id = "load-input";
  const applySp = el("button", { class: "btn small", id: "apply-setpoint", text: "Apply" });
  const applyLoad = el("button", { class: "btn small", id: "apply-load", text: "Apply" });
  setpoint.querySelector(".input-row").append(applySp);
  load.querySelector(".input-row").append(applyLoad);
  const emode = field({
    path: "engine_mode",
    label: "Engine mode",
    type: "select",
    value: "throttle",
    options: [
      ["throttle", "Throttle position (α)"],
      ["torque", "Torque control (n/T)"],
      ["speed", "Speed control (T/n)"],
    ],
  });
  emode._input.id = "engine-mode-select";
  const etorque = field({
    path: "engine_torque_nm",
    label: "Engine torque setpoint",
    unit: "Nm",
    type: "number",
    min: -100,
    max: 400,
    value: 50,
    step: 1,
    limits: () =>
      st.ranges && st.ranges.engine_torque_nm
        ? { min: Math.ceil(st.ranges.engine_torque_nm.min * 10) / 10, max: Math.floor(st.ranges.engine_torque_nm.max * 10) / 10 }
        : {},
  });
  etorque._input.id = "engine-torque-input";
  const etorqueRange = el("div", { class: "range-note", id: "engine-torque-range" });
  etorque.append(etorqueRange);
  const applyTorque = el("button", { class: "btn small", id: "apply-engine-torque", text: "Apply" });
  etorque.querySelector(".input-row").append(applyTorque);
  const pairNote = el("div", { class: "muted small", id: "mode-pair" });
  const thrNote = el("div", { class: "muted small", id: "throttle-note" });
  const controls = [mode, setpoint, load, thr, emode, etorque];
  const byCmd = {
    dyno_mode: mode,
    setpoint_rpm: setpoint,
    load_torque_nm: load,
    throttle_deg: thr,
    engine_mode: emode,
    engine_torque_nm: etorque,
  };
  const showMode = () => {
    const m = mode._input.value,
      e = emode._input.value;
    setpoint.hidden = m !== "speed" && e !== "speed";
    setpoint.querySelector(".flabel").firstChild.textContent = e === "speed" ? "Engine speed setpoint" : "Speed setpoint";
    load.hidden = m !== "torque";
    etorque.hidden = e !== "torque";
    if (e !== "throttle") thr._input.disabled = slider.disabled = true;
    else if (st.running && !st.tripped) thr._input.disabled = slider.disabled = false;
    thrNote.textContent = e === "throttle" ? "" : `held by the engine's ${e} controller`;
    pairNote.textContent = `Mode pair: ${MODE_PAIRS[`${m}/${e}`] || "—"}`;
  };
  showMode();

  const controlPanel = el(
    "section",
    { class: "panel controls", "aria-label": "Bench controls" },
    estop,
    el("h2", { text: "Session" }),
    el(
      "details",
      { class: "setup", id: "session-setup", open: true },
      el("summary", { text: "Session setup" }),
      setup.node,
      ecBox,
      setup.formError,
    ),
    el("div", { class: "btn-row" }, startBtn, stopBtn),
    startMode,
    sessionMsg,
    sessionInfo,
    statePanel,
    el("h2", { text: "Dynamometer" }),
    mode,
    setpoint,
    load,
    el("h2", { text: "Engine" }),
    emode,
    etorque,
    pairNote,
    el("h2", { text: "Throttle" }),
    thr,
    thrNote,
    el(
      "div",
      { class: "kbd-help" },
      el("div", {}, el("kbd", { text: "Esc" }), " emergency stop"),
      el(
        "div",
        {},
        el("kbd", { text: "S" }),
        " start  ",
        el("kbd", { text: "X" }),
        " stop  ",
        el("kbd", { text: "L" }),
        " charts live",
      ),
      el(
        "div",
        {},
        el("kbd", { text: "[" }),
        el("kbd", { text: "]" }),
        " throttle −/+ 1°  ",
        el("kbd", { text: "{" }),
        el("kbd", { text: "}" }),
        " ±5°",
      ),
    ),
  );

  // ---- live display: tiles and strip charts of any streamed channel, laid out per browser ----
  const buffer = new LiveBuffer();
  const unitMap = {};
  const display = { layout: null, names: [], unitOf: (n) => unitMap[n] || "-", dirty: true };
  const readouts = el("div", { class: "readouts", id: "readouts" });
  let tiles = [];
  const chartGrid = el("div", { class: "chart-grid", id: "chart-grid" });
  let charts = [];
  const liveBtn = el("button", {
    class: "btn small live-btn",
    id: "charts-live",
    hidden: true,
    title: "Resume following live data (L)",
    text: "▶ Live",
  });
  const pausedNote = el("span", {
    class: "paused-note",
    id: "paused-note",
    hidden: true,
    text: "Charts zoomed (linked) — data keep recording",
  });
  const windowBox = el("span", { class: "window-box" });
  const addTileBtn = el("button", { class: "btn small", id: "tile-add", title: "Add a readout tile", text: "+ tile" });
  const addChartBtn = el("button", { class: "btn small", id: "chart-add", title: "Add a strip chart", text: "+ chart" });
  const resetLayoutBtn = el("button", {
    class: "btn small",
    id: "layout-reset",
    title: "Back to the default tiles, charts and window",
    text: "Default layout",
  });
  const changed = () => {
    saveLayout(display.layout);
    display.dirty = true;
  };

  function buildTiles() {
    const L = display.layout;
    tiles = L.tiles.map((name, i) => {
      const v = el("span", { class: "tile-v", id: `ro-${i}`, text: "—" });
      const pick = channelSelect({
        id: `tile-pick-${i}`,
        names: display.names,
        value: name,
        unitOf: display.unitOf,
        ariaLabel: `Tile ${i + 1} channel`,
        onChange: (n) => {
          L.tiles[i] = n;
          changed();
          buildTiles();
        },
      });
      const drop = el("button", {
        class: "tile-x",
        title: "Remove this tile",
        "aria-label": `Remove tile ${i + 1}`,
        text: "×",
        disabled: L.tiles.length === 1,
      });
      drop.addEventListener("click", () => {
        L.tiles.splice(i, 1);
        changed();
        buildTiles();
      });
      // a select cannot wrap its text: the label shows the channel's full name (wrapping) and the
      // transparent picker lies over it, so a click on the label opens the picker
      const full = pick.selectedIndex >= 0 ? pick.options[pick.selectedIndex].text : name;
      pick.title = full;
      const head = el(
        "div",
        { class: "tile-head", title: full },
        el("span", { class: "tile-k", id: `tile-label-${i}`, text: full.replace(/ \[[^\]]*\]$/, "") }),
        pick,
      );
      return {
        name,
        v,
        node: el(
          "div",
          { class: "tile", id: `tile-${i}`, title: full },
          head,
          drop,
          v,
          el("span", { class: "tile-u", text: display.unitOf(name) }),
        ),
      };
    });
    readouts.replaceChildren(...tiles.map((t) => t.node));
    addTileBtn.disabled = L.tiles.length >= MAX_TILES;
    paintTiles();
  }
  function paintTiles() {
    for (const t of tiles) {
      const v = buffer.last(t.name);
      t.v.textContent = v === null ? "—" : fmt(Math.abs(v) < 1e-6 ? 0 : v, DECIMALS[display.unitOf(t.name)] ?? 2);
    }
  }

  async function buildCharts() {
    const L = display.layout;
    for (const c of charts) c.purge();
    charts = L.charts.map((spec, i) => {
      const box = el("div", { class: "chart", id: `chart-${i}` });
      const lock = el("input", { type: "checkbox", id: `ylock-${i}`, checked: Boolean(spec.yLock) });
      const drop = el("button", {
        class: "btn small",
        id: `chart-remove-${i}`,
        title: "Remove this chart",
        text: "×",
        disabled: L.charts.length === 1,
      });
      const chart = new LiveChart(box, {
        channels: spec.channels,
        yLock: spec.yLock,
        unitOf: display.unitOf,
        placeholder: "No data — start a session (S)",
        onXZoom: setZoom,
        onYLock: (r) => {
          spec.yLock = r;
          lock.checked = Boolean(r);
          changed();
        },
      });
      lock.addEventListener("change", () => {
        chart.setLock(lock.checked);
        chart.render(buffer, L.windowS);
      });
      drop.addEventListener("click", () => {
        L.charts.splice(i, 1);
        changed();
        buildCharts();
      });
      const picker = channelChecks({
        id: `chart-pick-${i}`,
        names: display.names,
        chosen: spec.channels,
        unitOf: display.unitOf,
        onChange: (names) => {
          spec.channels = names;
          changed();
          buildCharts().then(() => {
            const d = document.getElementById(`chart-pick-${i}`);
            if (d) d.open = true;
          });
        },
      });
      chart.node = el(
        "div",
        { class: "chart-cell" },
        el(
          "div",
          { class: "chart-tools" },
          picker,
          el(
            "label",
            { class: "small ylock", title: "Keep this chart's y range (zoom it in y to set the range)" },
            lock,
            " lock y",
          ),
          drop,
        ),
        box,
      );
      return chart;
    });
    chartGrid.replaceChildren(...charts.map((c) => c.node));
    addChartBtn.disabled = L.charts.length >= MAX_CHARTS;
    await Promise.all(charts.map((c) => c.init()));
    setZoom(zoomRange); // a new chart joins the linked zoom
  }
  // linked x-zoom: zooming one chart zooms them all (and pauses following); a reset (double click) or Live resumes
  let zoomRange = null;
  function setZoom(range) {
    zoomRange = range;
    for (const c of charts) c.xRange = range;
    liveBtn.hidden = pausedNote.hidden = !range;
    display.dirty = true;
  }
  // Redraws are paced by their cost: a plotly redraw takes a fixed ~10-40 ms per chart, so each tick
  // draws the charts due within a budget and the next tick waits at least twice as long as this one took;
  // the charts never take more than about a third of the page's main thread, whatever the window.
  let due = [];
  function redraw(budgetMs = Infinity) {
    if (!display.layout) return;
    if (display.dirty) {
      display.dirty = false;
      due = [...due.filter((c) => charts.includes(c)), ...charts.filter((c) => !due.includes(c))];
    } // the ones left over go first
    const t0 = performance.now();
    while (due.length && performance.now() - t0 < budgetMs) due.shift().render(buffer, display.layout.windowS);
  }
  function redrawLoop() {
    const t0 = performance.now();
    redraw(FRAME_BUDGET_MS);
    flushTimer = setTimeout(redrawLoop, Math.max(FLUSH_MS, 2 * (performance.now() - t0)));
  }
  addTileBtn.addEventListener("click", () => {
    display.layout.tiles.push(display.layout.tiles[display.layout.tiles.length - 1] || "speed_rpm");
    changed();
    buildTiles();
  });
  addChartBtn.addEventListener("click", () => {
    display.layout.charts.push({ channels: ["speed_rpm"], yLock: null });
    changed();
    buildCharts();
  });
  resetLayoutBtn.addEventListener("click", () => {
    display.layout = clearLayout();
    setZoom(null);
    mountDisplay();
  });
  function mountDisplay() {
    windowBox.replaceChildren(
      el("span", { class: "small muted", text: "Window" }),
      windowSelect(display.layout.windowS, (w) => {
        display.layout.windowS = w;
        setZoom(null);
        changed();
      }),
    );
    buildTiles();
    return buildCharts();
  }
  const chartPanel = el(
    "section",
    { class: "panel charts-panel", "aria-label": "Live charts" },
    el(
      "div",
      { class: "charts-head" },
      readouts,
      el("div", { class: "charts-tools" }, pausedNote, liveBtn, windowBox, addTileBtn, addChartBtn, resetLayoutBtn),
    ),
    chartGrid,
  );
  chartPanel.insertBefore(alarmPanel, chartGrid);
  chartPanel.insertBefore(limitsBox, chartGrid);
  root.append(el("div", { class: "bench-layout" }, controlPanel, chartPanel));

  // ---- banners / trip modal ----
  const banner = $("#banner");
  // ---- render the server's state (GET /live); the page keeps no copy of its own ----
  function renderState(ls) {
    st.live = ls;
    st.ranges = ls.ranges;
    stats.state = ls.state;
    const safe = ls.state === "safe";
    st.tripped = safe;
    if (safe || ls.state === "ended") st.estopSent = false;
    else if (!st.estopSent) st.stopping = false; // an e-stop on its way keeps the console quiet until it lands
    stateLine.replaceChildren(
      "State: ",
      el("strong", { class: `badge st-${ls.state}`, text: safe ? "safe state" : ls.state }),
      ls.state === "paused" ? " — demand held" : "",
    );
    safeBox.hidden = !safe;
    if (safe) {
      safeBox.replaceChildren(
        el("strong", { text: ls.safe_cause === "e_stopped" ? "EMERGENCY STOP" : "TRIP" }),
        el("p", { class: "small", id: "safe-detail", text: ls.safe_detail }),
        el("p", {
          class: "small muted",
          text: ls.tail_done
            ? "Coast-down recorded; the bench holds (throttle closed, fuel cut)."
            : "Recording the coast-down: throttle closed, fuel cut, dyno braking or off.",
        }),
        resetBtn,
        el("p", {
          class: "small muted",
          id: "reset-reason",
          hidden: ls.tail_done,
          text: ls.tail_done ? "" : `Reset is available once the coast-down is recorded: ${fmt(ls.tail_remaining_s, 1)} s left.`,
        }),
      );
      banner.hidden = false;
      banner.className = "banner trip";
      banner.textContent = `SAFE STATE — ${ls.safe_cause === "e_stopped" ? "emergency stop" : "trip"}: ${ls.safe_detail}`;
    } else {
      const active = ls.alarms.filter((x) => !x.acknowledged_by && x.cleared_time_s === null);
      const last = active[active.length - 1];
      banner.hidden = !last;
      banner.className = "banner warn";
      banner.textContent = last
        ? `${last.limit} ${last.level} at ${fmt(last.time_s, 2)} s: ${fmt(last.value, 1)} ${last.unit} beyond ${last.limit_value} ${last.unit}`
        : "";
    }
    readouts.classList.toggle("safe", safe);
    const lr = ls.ranges.load_torque_nm;
    loadRange.textContent = `allowed ${fmt(lr.min, 1)} … ${fmt(lr.max, 1)} Nm at ${fmt(ls.readouts.speed_rpm ?? 0, 0)} rpm (dyno envelope)`;
    load._input.min = lr.min;
    load._input.max = lr.max;
    const sr = ls.ranges.setpoint_rpm,
      tr = ls.ranges.throttle_deg;
    const held = ls.demand.dyno_mode === "speed" && ls.demand.engine_mode === "throttle";
    setpointRange.textContent = `allowed ${fmt(sr.min, 0)} … ${fmt(sr.max, 0)} rpm (${held ? `where the dyno holds the throttle's ${fmt(ls.demand.throttle_deg, 1)}°, ` : ""}below the overspeed trip)`;
    setpoint._input.min = sr.min;
    setpoint._input.max = sr.max;
    thrRange.textContent = `allowed ${fmt(tr.min, 1)} … ${fmt(tr.max, 1)} deg at ${fmt(ls.readouts.speed_rpm ?? 0, 0)} rpm${held ? " (what the dyno holding the speed absorbs)" : ""}`;
    thr._input.min = slider.min = tr.min;
    thr._input.max = slider.max = tr.max;
    sliderMin.textContent = fmt(tr.min, 0);
    sliderMax.textContent = `${fmt(tr.max, 0)}°`;
    renderSequence(ls.sequence);
    const er = ls.ranges.engine_torque_nm;
    if (er)
      etorqueRange.textContent = `allowed ${fmt(er.min, 1)} … ${fmt(er.max, 1)} Nm at ${fmt(ls.readouts.speed_rpm ?? 0, 0)} rpm (engine envelope and what the dyno absorbs)`;
    emode._input.title = ls.engine_control || "start the session with engine control to use n/T and T/n";
    renderAlarms(ls.alarms);
    renderLimits(ls);
    pauseBtn.textContent = ls.state === "paused" ? "Resume" : "Pause";
    refreshButtons();
  }
  function renderAlarms(alarms) {
    $("#alarm-empty", alarmPanel).hidden = alarms.length > 0;
    alarmBody.replaceChildren(
      ...alarms
        .slice()
        .reverse()
        .map((x) =>
          el(
            "tr",
            { class: `lvl-${x.level} ${x.acknowledged_by ? "" : "unacked"}` },
            el("td", { text: fmt(x.time_s, 3) }),
            el("td", { text: x.limit }),
            el("td", { text: x.channel }),
            el("td", { text: x.level }),
            el("td", { text: `${fmt(x.value, 1)} ${x.unit}` }),
            el("td", { text: x.limit_value === null ? `— (by ${x.by})` : `${x.limit_value} ${x.unit}` }),
            el("td", { text: x.reaction }),
            el("td", { text: x.cleared_time_s === null ? "active" : fmt(x.cleared_time_s, 3) }),
            el("td", { text: ackText(x), title: ackTitle(x) }),
          ),
        ),
    );
    ackBtn.disabled = !st.running || !alarms.some((x) => !x.acknowledged_by);
  }
  async function refreshState() {
    if (!st.runId || !st.running) return;
    try {
      renderState(await api.liveState(st.runId));
    } catch {
      /* the end message follows */
    }
  }
  /** Every command control set to the server's demand `d` (at attach, and after a reset changed it). */
  // a demand the server derived (a bumpless reset holds the present speed) is shown rounded: 1.2e-21 rpm is 0
  const shown = (v, digits) => (v === null || v === undefined ? "" : Math.round(v * 10 ** digits) / 10 ** digits);
  function showDemand(d) {
    thr._input.value = slider.value = shown(d.throttle_deg, 2);
    lastThrottle = d.throttle_deg;
    mode._input.value = d.dyno_mode;
    setpoint._input.value = shown(d.setpoint_rpm, 1);
    load._input.value = shown(d.load_torque_nm, 2);
    emode._input.value = d.engine_mode || "throttle";
    if (d.engine_torque_nm !== undefined && d.engine_torque_nm !== null)
      etorque._input.value = Math.round(d.engine_torque_nm * 10) / 10;
    st.mode = d.dyno_mode;
    showMode();
  }
  async function liveAction(action, body, msg = sessionMsg) {
    msg.textContent = "";
    try {
      limitsKey = "";
      const ls = await api.liveAction(st.runId, st.token, action, body);
      renderState(ls);
      if (action === "reset" && ls.demand && ls.demand.dyno_mode) showDemand(ls.demand); // a reset sets its own demand
    } catch (e) {
      msg.textContent = humanize(e);
    }
  }
  const PHASE = { start: "starting", settle: "settling", dwell: "dwell" };
  function renderSequence(q) {
    seqBox.hidden = !q;
    if (!q) return;
    const where =
      q.state === "running" ? `step ${q.step}/${q.n_steps}${q.label ? ` “${q.label}”` : ""} (${PHASE[q.phase]})` : `${q.state}`;
    const skipped = q.skipped || [];
    seqLine.replaceChildren(
      "Sequence: ",
      el("strong", { text: where }),
      ` · ${q.n_points} stationary point${q.n_points === 1 ? "" : "s"} recorded`,
      ...(skipped.length
        ? [
            el("br"),
            el("span", {
              id: "seq-skipped",
              text: `Skipped: ${skipped.map((k) => `step ${k.step}${k.label ? ` “${k.label}”` : ""} at ${fmt(k.time_s, 1)} s by ${k.by}`).join("; ")}`,
            }),
          ]
        : []),
    );
  }
  ackBtn.addEventListener("click", () => liveAction("acknowledge"));
  skipBtn.addEventListener("click", () => {
    skipBtn.disabled = true;
    liveAction("skip");
  });
  resetBtn.addEventListener("click", () => liveAction("reset", { acknowledge: true }));
  pauseBtn.addEventListener("click", () => liveAction(st.live && st.live.state === "paused" ? "resume" : "pause"));

  function refreshButtons() {
    const operating = st.running && !st.tripped;
    startBtn.disabled = st.running;
    stopBtn.disabled = !st.running;
    estop.disabled = !st.running;
    const tailLeft = st.live && st.live.state === "safe" && !st.live.tail_done;
    resetBtn.disabled = !(st.running && st.live && st.live.state === "safe") || tailLeft;
    resetBtn.title = tailLeft
      ? `The coast-down tail is still being recorded: ${fmt(st.live.tail_remaining_s, 1)} s left`
      : "Acknowledge the alarms and return from the safe state to running";
    const q = st.live && st.live.sequence;
    pauseBtn.disabled = !operating || !q; // pause holds a live sequence; a session without one refuses it (409)
    skipBtn.disabled = !(st.running && !st.stopping && st.live && st.live.state === "running" && q && q.state === "running");
    for (const c of controls) c._input.disabled = !operating;
    slider.disabled = !operating;
    applySp.disabled = applyLoad.disabled = applyTorque.disabled = !operating;
    // the engine modes need the session's engine control; the throttle is the controller's in n/T and T/n
    emode._input.disabled = !operating || !(st.live && st.live.engine_control);
    if (emode._input.value !== "throttle") thr._input.disabled = slider.disabled = true;
    for (const f of [...setup.fields, ...Object.values(ecSetup)]) f._input.disabled = st.running;
    const det = document.getElementById("session-setup");
    if (det) det.open = !st.running; // while running, the operator controls need the room
  }
  refreshButtons();

  function statusBar() {
    setStatus({
      run: st.runId ? st.runId.slice(0, 8) : null,
      status: stats.status,
      mode: st.mode,
      rtf: st.rtf ? st.rtf + "×" : null,
      time: st.lastT === null ? null : st.lastT.toFixed(2) + " s",
      frames: stats.frames,
      dropped: stats.dropped,
    });
  }

  // ---- stream ----
  function onFrame(f) {
    stats.frames += 1;
    stats.dropped = f.dropped || 0;
    stats.status = f.status;
    const n = f.t.length;
    if (!n) return;
    stats.points += n;
    st.lastT = f.t[n - 1];
    stats.lastT = st.lastT;
    // within a second (wall time) of its duration the session ends by itself: the lease need not be renewed again
    if (st.maxDurationS && (st.maxDurationS - st.lastT) / (st.rtf || 1) < 1.0) sessionEnding(st.runId);
    // the speed control error means nothing outside speed mode (the setpoint is stale there)
    const modes = f.channels.dyno_mode,
      err = f.channels.speed_error_rpm;
    const cols = modes && err ? { ...f.channels, speed_error_rpm: err.map((v, k) => (modes[k] === 1 ? v : null)) } : f.channels;
    buffer.push(f.t, cols);
    display.dirty = true;
    paintTiles();
    const ch = f.channels;
    const last = (k) => (ch[k] && ch[k].length ? ch[k][ch[k].length - 1] : null);
    stats.speed = last("speed_rpm");
    if (stats.speed !== null) st.lastSpeed = stats.speed;
    if (last("dyno_torque_nm") !== null) st.lastDynoTorque = last("dyno_torque_nm");
    // under engine control (n/T, T/n) the greyed throttle shows what the controller commands now
    const thrNow = last("throttle_command_deg");
    if (thrNow !== null && emode._input.value !== "throttle" && !st.tripped) {
      const v = Math.round(thrNow * 100) / 100;
      thr._input.value = slider.value = v;
      lastThrottle = v;
    }
    const m = last("dyno_mode");
    if (m !== null) st.mode = MODE_BY_CODE[m] || m;
    statusBar();
  }
  function onEvent(ev) {
    stats.events.push(ev);
    const kind = ev.kind || ev.event;
    if (kind === "trip" || kind === "emergency_stop") st.stopping = true; // stop sending commands at once
    if (kind === "emergency_stop") toast("Emergency stop executed: safe state", "bad");
    else if (kind === "trip") toast(`Trip: ${ev.message}`, "bad");
    else if (kind === "lease_takeover") {
      toast(ev.message, "bad");
      sessionMsg.textContent = ev.message;
    } else if (kind === "unattended_stop") toast("Session stopped: nobody held the control lease", "bad");
    if (kind === "sequence" && /^sequence completed/.test(ev.message || "")) sessionEnding(st.runId); // the session ends with it
    if (["alarm", "alarm_cleared", "trip", "emergency_stop", "state", "limit_change", "acknowledge", "sequence"].includes(kind))
      refreshState();
  }
  async function onEnd(end) {
    stats.status = end.status;
    await finished(end.status);
  }
  async function finished(status) {
    const id = st.runId;
    st.running = false;
    st.tripped = false;
    clearInterval(st.stateTimer);
    held.clear();
    // the next session starts in the mode its setup shows, speed control unless chosen otherwise
    setup.byPath.get("dyno.mode")._input.value = "speed";
    emode._input.value = "throttle";
    showMode();
    describeStart();
    if (st.stream) {
      st.stream.close();
      st.stream = null;
    }
    stats.status = status;
    let reason = "";
    try {
      const run = await api.getRun(id);
      reason = run.reason;
      renderAlarms(run.summary.alarms || []);
    } catch {
      /* keep going */
    }
    banner.hidden = true;
    safeBox.hidden = true;
    stateLine.replaceChildren("State: ", el("strong", { class: `badge st-${status}`, text: `ended (${status})` }));
    sessionInfo.replaceChildren(
      `Session ${id.slice(0, 8)} ended: `,
      el("strong", { text: status }),
      reason ? ` — ${reason}. ` : ". ",
      el("a", { href: `#/runs/${id}`, text: "Open run" }),
    );
    refreshButtons();
    statusBar();
  }
  function connect() {
    st.stream = openStream(st.runId, {
      onFrame,
      onEvent,
      onEnd,
      onOpen: () => {
        st.reconnects = 0;
      },
      onClose: async (info) => {
        if (info.byClient || info.ended || !st.running) return;
        // unexpected close: check whether the run is still live, then reconnect and backfill
        try {
          const run = await api.getRun(st.runId);
          if (!["queued", "running"].includes(run.status)) return finished(run.status);
        } catch {
          /* retry below */
        }
        if (++st.reconnects > 5) {
          sessionMsg.textContent = "The live stream was lost; reload the page to reconnect.";
          return;
        }
        setTimeout(async () => {
          if (st.running) {
            await backfill(st.lastT);
            connect();
          }
        }, 500 * st.reconnects);
      },
    });
  }
  async function backfill(t0, runId = st.runId) {
    try {
      const sig = await api.signals(runId, { channels: display.names, t0: t0 ?? undefined, maxPoints: 3000 });
      if (sig.t.length) onFrame({ t: sig.t, channels: sig.channels, dropped: stats.dropped, status: stats.status });
    } catch {
      /* the stream fills in */
    }
  }

  function saveSession() {
    held.set({ id: st.runId, token: st.token, rtf: st.rtf });
  }

  async function attach(run, token) {
    st.runId = run.id;
    stats.runId = run.id;
    st.running = true;
    st.stopping = false;
    st.estopSent = false;
    st.token = token;
    st.rtf = run.config.realtime_factor;
    st.maxDurationS = run.config.max_duration_s;
    stats.status = run.status;
    const l = await api.lease(run.id, token);
    st.token = l.token;
    saveSession();
    // the app shell's session bar renews the lease on every page (web/js/session.js)
    st.stateTimer = setInterval(refreshState, 500);
    refreshState();
    const d = (run.live && run.live.demand) || {
      throttle_deg: run.config.initial.throttle_deg,
      dyno_mode: run.config.dyno.mode,
      setpoint_rpm: run.config.dyno.setpoint_rpm,
      load_torque_nm: 0,
      engine_mode: run.config.engine_control ? run.config.engine_control.mode : "throttle",
    };
    showDemand(d);
    sessionInfo.replaceChildren(
      "Session ",
      el("a", { href: `#/runs/${run.id}`, text: run.id.slice(0, 8) }),
      ` running at ${st.rtf}× real time.`,
    );
    refreshButtons();
    statusBar();
    connect();
  }

  async function start() {
    if (st.running || st.tripped) return;
    sessionMsg.textContent = "";
    if (!setup.validate()) return;
    const cfg = nest(setup.values());
    cfg.kind = "live";
    Object.values(ecSetup).forEach((f) => setFieldError(f, ""));
    const ec = engineControlDoc();
    if (ec) cfg.engine_control = ec;
    startBtn.disabled = true;
    try {
      const created = await api.createRun(cfg);
      buffer.clear();
      setZoom(null);
      Object.assign(stats, { frames: 0, points: 0, speed: null, dropped: 0, events: [] });
      st.lastT = null;
      paintTiles();
      const run = await api.getRun(created.id);
      await attach(run, null);
      toast("Live session started", "ok");
    } catch (e) {
      if (e instanceof ApiError && e.field && e.field.startsWith("engine_control")) showEcError(e);
      else if (e instanceof ApiError && e.field && !setup.showApiError(e)) sessionMsg.textContent = humanize(e);
      else if (!(e instanceof ApiError && e.field)) sessionMsg.textContent = humanize(e);
      st.running = false;
      refreshButtons();
    }
  }
  async function stop() {
    if (!st.running) return;
    st.stopping = true;
    sessionEnding(st.runId); // no lease renewal races the end
    clearTimeout(thrTimer);
    queued = null;
    try {
      await api.stop(st.runId, st.token);
    } catch (e) {
      st.stopping = false;
      sessionMsg.textContent = humanize(e);
    }
  }
  function quietForEstop() {
    st.stopping = true;
    st.estopSent = true; // nothing queued may reach the bench after the e-stop
    clearTimeout(thrTimer);
    queued = null;
  }
  const onShellEstop = (e) => {
    if (e.detail && e.detail.id === st.runId) quietForEstop();
  };
  window.addEventListener("eb:estop", onShellEstop);
  async function emergencyStop() {
    if (!st.running) return;
    quietForEstop();
    estop.classList.add("fired");
    try {
      await api.estop(st.runId, st.token);
      toast("Emergency stop sent", "bad");
    } catch (e) {
      st.stopping = false;
      sessionMsg.textContent = `Emergency stop failed: ${humanize(e)}`;
    }
  }

  // ---- commands ----
  let sending = null,
    queued = null;
  /** Why `cmd` would unload the dyno under load (the server's interlock, seen from the last sample), or null. */
  function unloadReason(cmd) {
    const lim = st.live && st.live.unload_interlock;
    const cur = st.live && st.live.demand && st.live.demand.dyno_mode;
    if (!lim || !cmd.dyno_mode || cmd.dyno_mode === cur || cmd.dyno_mode === "speed") return null;
    if (cmd.dyno_mode === "torque" && !(cmd.load_torque_nm !== undefined && Math.abs(cmd.load_torque_nm) <= lim.torque_nm))
      return null;
    const absorbed = st.lastDynoTorque ?? 0,
      speed = st.lastSpeed ?? 0;
    if (Math.abs(absorbed) <= lim.torque_nm && speed <= lim.speed_rpm) return null;
    const what =
      cmd.dyno_mode === "off" ? "Dyno off unloads the engine" : `Torque control at ${cmd.load_torque_nm} Nm drops the load`;
    return `${what} at ${fmt(speed, 0)} rpm with ${fmt(absorbed, 1)} Nm absorbed (the interlock holds above ${lim.torque_nm} Nm or ${lim.speed_rpm} rpm).`;
  }
  async function command(cmd) {
    if (!st.running || st.tripped || st.stopping) return;
    const unload = cmd.confirm ? null : unloadReason(cmd);
    if (unload) {
      confirmUnload(cmd, unload); // the server would refuse it (409 on confirm) without the operator's confirmation
      return;
    }
    for (const k of Object.keys(cmd)) if (byCmd[k]) setFieldError(byCmd[k], "");
    if (sending) {
      queued = { ...(queued || {}), ...cmd };
      return;
    }
    sending = api
      .command(st.runId, st.token, cmd)
      .then((d) => {
        st.mode = d.dyno_mode;
        statusBar();
        mode._input.value = d.dyno_mode;
        emode._input.value = d.engine_mode;
        showMode();
      })
      .catch((e) => {
        if (e.field === "confirm" && e.status === 409 && !cmd.confirm) {
          confirmUnload(cmd, humanize(e));
          return;
        }
        const target = byCmd[e.field] || (e.field === "X-Lease-Token" ? null : byCmd[Object.keys(cmd)[0]]);
        if (target) setFieldError(target, humanize(e));
        else sessionMsg.textContent = humanize(e);
      })
      .finally(() => {
        sending = null;
        if (queued) {
          const q = queued;
          queued = null;
          command(q);
        }
      });
  }
  // the unload interlock: the server holds a command that would unload the dyno under load until
  // the operator confirms it here; cancelling puts the controls back to the server's demand
  const interlockText = el("p", { id: "interlock-message" });
  const interlockYes = el("button", { class: "btn danger", id: "interlock-confirm", text: "Unload the dyno" });
  const interlockNo = el("button", { class: "btn", id: "interlock-cancel", text: "Cancel" });
  const interlockDialog = el(
    "dialog",
    { class: "interlock-dialog", id: "interlock-dialog", "aria-labelledby": "interlock-title" },
    el("h2", { id: "interlock-title", text: "Unload the dyno under load?" }),
    interlockText,
    el("p", { class: "small muted", text: "Nothing then holds the engine's speed but the overspeed limit." }),
    el("div", { class: "btn-row" }, interlockNo, interlockYes),
  );
  root.append(interlockDialog);
  let pendingUnload = null;
  function confirmUnload(cmd, message) {
    pendingUnload = cmd;
    interlockText.textContent = message;
    if (!interlockDialog.open) interlockDialog.showModal();
    interlockNo.focus(); // the safe choice has the focus
  }
  interlockYes.addEventListener("click", () => {
    const cmd = pendingUnload;
    pendingUnload = null;
    interlockDialog.close();
    sessionMsg.textContent = "";
    if (cmd) command({ ...cmd, confirm: true });
  });
  interlockDialog.addEventListener("close", () => {
    if (pendingUnload === null) return;
    pendingUnload = null; // cancelled (button or Esc): nothing was sent; show what the bench does
    sessionMsg.textContent = "Cancelled: the dyno keeps its mode.";
    if (st.live && st.live.demand && st.live.demand.dyno_mode) showDemand(st.live.demand);
    refreshState();
  });
  interlockNo.addEventListener("click", () => interlockDialog.close());
  let thrTimer = null,
    lastThrottle = null;
  function setThrottle(v, { immediate = false } = {}) {
    const r = rangeOf("throttle_deg")();
    v = Math.max(r.min ?? 0, Math.min(r.max ?? 90, Math.round(v * 10) / 10));
    if (v === lastThrottle) return;
    lastThrottle = v;
    slider.value = v;
    thr._input.value = v;
    setFieldError(thr, "");
    clearTimeout(thrTimer);
    if (immediate) command({ throttle_deg: v });
    else thrTimer = setTimeout(() => command({ throttle_deg: v }), 80);
  }
  slider.addEventListener("input", () => setThrottle(Number(slider.value)));
  thr._input.addEventListener("keydown", (e) => {
    if (e.key === "Enter") {
      e.preventDefault();
      if (!validateField(thr)) setThrottle(Number(thr._input.value), { immediate: true });
    }
  });
  thr._input.addEventListener("change", () => {
    if (!validateField(thr)) setThrottle(Number(thr._input.value), { immediate: true });
  });
  mode._input.addEventListener("change", () => {
    // bumpless: speed control holds the present speed, torque control the present dyno torque;
    // the operator then moves the setpoint or the load from there
    const m = mode._input.value;
    const cmd = { dyno_mode: m };
    if (m === "speed" && st.lastSpeed !== null)
      setpoint._input.value = Math.min(8000, Math.max(0, Math.round(st.lastSpeed / 10) * 10));
    if (m === "torque" && st.lastDynoTorque !== null)
      load._input.value = Math.min(300, Math.max(-300, Math.round(st.lastDynoTorque * 10) / 10));
    if (!MODE_PAIRS[`${m}/${emode._input.value}`]) {
      emode._input.value = "throttle";
      cmd.engine_mode = "throttle";
    } // back to the throttle, where it is
    showMode();
    if (m === "speed" && !validateField(setpoint)) cmd.setpoint_rpm = Number(setpoint._input.value);
    if (m === "torque" && !validateField(load)) cmd.load_torque_nm = Number(load._input.value);
    command(cmd);
  });
  emode._input.addEventListener("change", () => {
    // bumpless: the server starts the controller at the present throttle and its set-point at the
    // present torque or speed; the fields show where the set-points start
    const e = emode._input.value;
    const cmd = { engine_mode: e };
    const r = (st.live && st.live.readouts) || {};
    if (DYNO_FOR_ENGINE[e] && mode._input.value !== DYNO_FOR_ENGINE[e]) {
      mode._input.value = DYNO_FOR_ENGINE[e];
      cmd.dyno_mode = DYNO_FOR_ENGINE[e];
    }
    if (e === "torque" && r.engine_torque_nm !== undefined) etorque._input.value = Math.round(r.engine_torque_nm * 10) / 10;
    if (e === "speed" && st.lastSpeed !== null) setpoint._input.value = Math.round(st.lastSpeed);
    if (e === "speed" && st.lastDynoTorque !== null) load._input.value = Math.round(st.lastDynoTorque * 10) / 10;
    if (e === "throttle" && r.throttle_deg !== undefined) {
      lastThrottle = Math.round(r.throttle_deg * 10) / 10;
      thr._input.value = slider.value = lastThrottle;
    }
    showMode();
    command(cmd);
  });
  const applyEngineTorque = () => {
    if (!validateField(etorque)) command({ engine_torque_nm: Number(etorque._input.value) });
  };
  applyTorque.addEventListener("click", applyEngineTorque);
  etorque._input.addEventListener("keydown", (e) => {
    if (e.key === "Enter") applyEngineTorque();
  });
  const applySetpoint = () => {
    if (!validateField(setpoint)) command({ setpoint_rpm: Number(setpoint._input.value) });
  };
  const applyLoadTorque = () => {
    if (!validateField(load)) command({ load_torque_nm: Number(load._input.value) });
  };
  applySp.addEventListener("click", applySetpoint);
  applyLoad.addEventListener("click", applyLoadTorque);
  setpoint._input.addEventListener("keydown", (e) => {
    if (e.key === "Enter") applySetpoint();
  });
  load._input.addEventListener("keydown", (e) => {
    if (e.key === "Enter") applyLoadTorque();
  });
  startBtn.addEventListener("click", start);
  stopBtn.addEventListener("click", stop);
  estop.addEventListener("click", emergencyStop);
  liveBtn.addEventListener("click", () => setZoom(null));

  function onKey(e) {
    if (e.key === "Escape") return; // the app shell's session bar owns Esc on every page
    const t = e.target;
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    if (t && ((t.tagName === "INPUT" && t.type !== "range") || t.tagName === "SELECT" || t.tagName === "TEXTAREA")) return;
    const cur = Number(slider.value);
    if (e.key === "s" || e.key === "S") {
      e.preventDefault();
      start();
    } else if (e.key === "x" || e.key === "X") {
      e.preventDefault();
      stop();
    } else if (e.key === "l" || e.key === "L") {
      e.preventDefault();
      setZoom(null);
    } else if (st.running && e.key === "]") setThrottle(cur + 1);
    else if (st.running && e.key === "[") setThrottle(cur - 1);
    else if (st.running && e.key === "}") setThrottle(cur + 5);
    else if (st.running && e.key === "{") setThrottle(cur - 5);
  }
  document.addEventListener("keydown", onKey);

  // ---- charts + flush loop ----
  let flushTimer = null;
  (async () => {
    const [, u] = await Promise.all([loadPlotly(), units()]);
    Object.assign(unitMap, u);
    // every streamed channel but the bit fields can be shown
    display.names = Object.keys(u).filter((n) => !["flags", "dyno_mode"].includes(n));
    display.layout = loadLayout(new Set(display.names));
    await mountDisplay();
    stats.chartsReady = true;
    redrawLoop();
    // a session this tab started before a reload: reattach (lease renewal with the saved token)
    const saved = held.get();
    if (saved && saved.id) {
      try {
        const run = await api.getRun(saved.id);
        if (run.status === "running") {
          await backfill(undefined, run.id);
          await attach(run, saved.token);
        } else await showEnded(run.id);
      } catch (e) {
        held.clear();
        // a short session (a sequence at a high real-time factor) can end while this page attaches to it:
        // the lease is refused (409 on status)
        if (e instanceof ApiError && e.field === "status") await showEnded(saved.id);
      }
    }
    if (!st.running) await listOtherSessions();
  })();

  /** The session this tab started ended before the page attached to it: its data and how it ended, once stored. */
  async function showEnded(id) {
    held.clear();
    st.runId = stats.runId = id;
    await backfill(undefined, id);
    for (let k = 0; k < 40; k++) {
      try {
        const run = await api.getRun(id);
        if (!["queued", "running"].includes(run.status)) return finished(run.status);
      } catch {
        break;
      }
      await new Promise((r) => setTimeout(r, 250));
    }
    st.running = false;
    refreshButtons();
  }

  // live sessions this tab did not start (another tab, a script): take control or stop them
  async function listOtherSessions() {
    let list;
    try {
      list = await api.listRuns({ kind: "live", status: "running", limit: 20, sort: "-created_at" });
    } catch {
      return;
    }
    if (!list.items.length || st.running) return;
    const rows = list.items.map((r) => {
      const take = el("button", {
        class: "btn small",
        text: "Take control",
        title: "Attach this console (needs the control lease to be free)",
      });
      const end = el("button", {
        class: "btn small",
        text: "Stop",
        title: "End the session normally (allowed while nobody holds the lease)",
      });
      const msg = el("div", { class: "form-error" });
      take.addEventListener("click", async () => {
        msg.textContent = "";
        let lease;
        try {
          lease = await api.lease(r.id, null);
        } catch (e) {
          // someone else controls it: offer an explicit takeover
          msg.textContent = humanize(e);
          if (e.status === 409 && !li.querySelector(".take-over")) {
            const over = el("button", {
              class: "btn small danger take-over",
              text: "Take over",
              title: "Take control from its holder (they are told)",
            });
            over.addEventListener("click", async () => {
              try {
                lease = await api.lease(r.id, null, true);
              } catch (e2) {
                msg.textContent = humanize(e2);
                return;
              }
              try {
                const run = await api.getRun(r.id);
                await backfill(undefined, r.id);
                await attach(run, lease.token);
              } catch (e3) {
                st.running = false;
                refreshButtons();
                msg.textContent = humanize(e3);
              }
            });
            msg.after(over);
          }
          return;
        }
        try {
          const run = await api.getRun(r.id);
          await backfill(undefined, r.id);
          await attach(run, lease.token);
        } catch (e) {
          st.running = false;
          refreshButtons();
          msg.textContent = humanize(e);
        }
      });
      end.addEventListener("click", async () => {
        msg.textContent = "";
        try {
          await api.stop(r.id, null);
          li.remove();
        } catch (e) {
          msg.textContent = humanize(e);
        }
      });
      const li = el(
        "li",
        {},
        el("a", { href: `#/runs/${r.id}`, text: r.label || r.id.slice(0, 8) }),
        el("span", { class: "muted", text: ` started ${new Date(r.created_at).toLocaleTimeString()} ` }),
        take,
        " ",
        end,
        msg,
      );
      return li;
    });
    sessionInfo.replaceChildren(
      el("div", { text: `${list.items.length} live session(s) running without this console:` }),
      el("ul", { class: "run-list", id: "other-sessions" }, rows),
    );
  }
  stats.chartPoints = () => charts.map((c) => c.samples);
  stats.chartView = () =>
    charts.map((c) => ({
      channels: c.channels,
      drawn: c.drawn,
      xRange: c.container._fullLayout.xaxis.range.map(Number),
      yRange: c.yRangeNow(),
      yLock: c.yLock,
      traces: c.container.data.map((d) => d.name),
      title: c.container._fullLayout.title.text,
    }));
  stats.layout = () => display.layout;
  // for bench/bench_live_display.py: one full redraw of every chart, timed [ms], and the sample store
  stats.timeRedraw = () => {
    const t0 = performance.now();
    display.dirty = true;
    redraw();
    return performance.now() - t0;
  };
  stats.buffer = buffer;

  return () => {
    document.removeEventListener("keydown", onKey);
    window.removeEventListener("eb:estop", onShellEstop);
    clearTimeout(flushTimer);
    for (const c of charts) c.purge();
    if (st.stream) st.stream.close();
    clearInterval(st.stateTimer);
    banner.hidden = true;
  };
}

// ---------------------------------------------------------------------------------------
async function renderBatch(root) {
  const form = buildForm(await withSchema("bench", batchSpecs()));
  const runBtn = el("button", {
    class: "btn primary",
    id: "batch-run",
    type: "submit",
    text: "Run bench test",
    title: "Submit (Ctrl+Enter)",
  });
  const msg = el("div", { class: "form-error", id: "batch-msg", role: "alert" });
  const recent = el("div", { id: "batch-recent" });
  const formEl = el(
    "form",
    { class: "panel batch-form", novalidate: true, id: "batch-form" },
    el("h2", { text: "Batch bench run" }),
    el("p", {
      class: "muted",
      text: "Simulates the bench at full speed (1 kHz) with the chosen throttle signal and dyno mode. Opens the run view with progress and cancel.",
    }),
    form.node,
    form.formError,
    msg,
    el("div", { class: "btn-row" }, runBtn, el("span", { class: "muted", text: "Ctrl+Enter submits" })),
  );
  formEl.addEventListener("submit", async (e) => {
    e.preventDefault();
    msg.textContent = "";
    form.clearErrors();
    if (!form.validate()) return;
    runBtn.disabled = true;
    try {
      const created = await api.createRun(batchConfig(form.values()));
      location.hash = `#/runs/${created.id}`;
    } catch (err) {
      if (err.field) form.showApiError(err);
      else msg.textContent = humanize(err);
    } finally {
      runBtn.disabled = false;
    }
  });
  formEl.addEventListener("keydown", (e) => {
    if (e.key === "Enter" && (e.ctrlKey || e.metaKey)) {
      e.preventDefault();
      formEl.requestSubmit();
    }
  });
  root.append(
    el(
      "div",
      { class: "batch-layout" },
      formEl,
      el("section", { class: "panel" }, el("h2", { text: "Recent bench runs" }), recent),
    ),
  );
  api
    .listRuns({ kind: "bench", limit: 8, sort: "-created_at" })
    .then((list) => {
      if (!list.items.length) {
        recent.append(el("p", { class: "muted", text: "No bench runs yet." }));
        return;
      }
      recent.append(
        el(
          "ul",
          { class: "run-list" },
          list.items.map((r) =>
            el(
              "li",
              {},
              el("a", { href: `#/runs/${r.id}`, text: r.label || r.id.slice(0, 8) }),
              " ",
              el("span", { class: `badge st-${r.status}`, text: r.status }),
              el("span", { class: "muted", text: ` ${fmt(r.sim_duration_s, 1)} s` }),
            ),
          ),
        ),
      );
    })
    .catch((e) => recent.append(el("p", { class: "form-error", text: humanize(e) })));
  return null;
}
