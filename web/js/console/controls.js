// The operator's controls: the dyno's mode, speed set-point and load, the engine's mode and torque
// set-point, the throttle (field, slider, keys). Each numeric control checks against the server's
// range at the present operating point (GET /live `ranges`) and says it; mode changes are bumpless.
// The controls show the server's demand when it sets one, and send through commands.js.
import { el, fmt, field, validateField, setFieldError } from "../ui.js";
import { commander } from "./commands.js";
import { MODE_PAIRS } from "../sequences.js";

/** The dyno mode each closed-loop engine mode pairs with. */
const DYNO_FOR_ENGINE = { torque: "speed", speed: "torque" };
// a demand the server derived (a bumpless reset holds the present speed) is shown rounded: 1.2e-21 rpm is 0
const shown = (v, digits) => (v === null || v === undefined ? "" : Math.round(v * 10 ** digits) / 10 ** digits);

const select = (path, label, value, options) => field({ path, label, type: "select", value, options });

/** The numeric controls: path, label, unit, min, max, value, step; the ids of the input, its range note and its Apply. */
const NUMERIC = {
  setpoint: ["setpoint_rpm", "Speed setpoint", "rpm", 0, 8000, 2000, 50, "setpoint-input", "setpoint-range", "apply-setpoint"],
  load: ["load_torque_nm", "Load torque", "Nm", -300, 300, 0, 1, "load-input", "load-range", "apply-load"],
  thr: ["throttle_deg", "Throttle", "deg", 0, 90, 5, 0.1, "throttle-input", "throttle-range", null],
  etorque: [
    ...["engine_torque_nm", "Engine torque setpoint", "Nm", -100, 400, 50, 1],
    ...["engine-torque-input", "engine-torque-range", "apply-engine-torque"],
  ],
};

/** A numeric control with its range note (`.range`) and, given an Apply id, an Apply button (`.apply`). */
function numeric([path, label, unit, min, max, value, step, id, rangeId, applyId], limits) {
  const f = field({ path, label, unit, type: "number", min, max, value, step, limits });
  f._input.id = id;
  f.range = el("div", { class: "range-note", id: rangeId });
  if (applyId) {
    f.apply = el("button", { class: "btn small", id: applyId, text: "Apply" });
    f.querySelector(".input-row").append(f.apply);
  }
  return f;
}

function buildFields(st) {
  const rangeOf = (name) => () => (st.ranges && st.ranges[name] ? { min: st.ranges[name].min, max: st.ranges[name].max } : {});
  const mode = select("dyno_mode", "Dyno mode", "speed", [
    ["speed", "Speed control"],
    ["torque", "Torque (load) control"],
    ["off", "Off (no load)"],
  ]);
  mode._input.id = "mode-select";
  const setpoint = numeric(NUMERIC.setpoint, rangeOf("setpoint_rpm"));
  const load = numeric(NUMERIC.load, rangeOf("load_torque_nm"));
  const thr = numeric(NUMERIC.thr, rangeOf("throttle_deg"));
  const emode = select("engine_mode", "Engine mode", "throttle", [
    ["throttle", "Throttle position (α)"],
    ["torque", "Torque control (n/T)"],
    ["speed", "Speed control (T/n)"],
  ]);
  emode._input.id = "engine-mode-select";
  const etorque = numeric(NUMERIC.etorque, () =>
    st.ranges && st.ranges.engine_torque_nm
      ? { min: Math.ceil(st.ranges.engine_torque_nm.min * 10) / 10, max: Math.floor(st.ranges.engine_torque_nm.max * 10) / 10 }
      : {},
  );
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
  for (const f of [setpoint, load, thr, etorque]) f.append(f.range);
  return { mode, setpoint, load, thr, emode, etorque, slider, sliderMin, sliderMax, rangeOf };
}

/** The ranges at the present operating point, written beside each control and set on its input. */
function showRanges(c, ls) {
  const { setpoint, load, thr, etorque, emode, slider, sliderMin, sliderMax } = c;
  const at = `at ${fmt(ls.readouts.speed_rpm ?? 0, 0)} rpm`;
  const lr = ls.ranges.load_torque_nm;
  load.range.textContent = `allowed ${fmt(lr.min, 1)} … ${fmt(lr.max, 1)} Nm ${at} (dyno envelope)`;
  load._input.min = lr.min;
  load._input.max = lr.max;
  const sr = ls.ranges.setpoint_rpm,
    tr = ls.ranges.throttle_deg;
  const held = ls.demand.dyno_mode === "speed" && ls.demand.engine_mode === "throttle";
  setpoint.range.textContent = `allowed ${fmt(sr.min, 0)} … ${fmt(sr.max, 0)} rpm (${held ? `where the dyno holds the throttle's ${fmt(ls.demand.throttle_deg, 1)}°, ` : ""}below the overspeed trip)`;
  setpoint._input.min = sr.min;
  setpoint._input.max = sr.max;
  thr.range.textContent = `allowed ${fmt(tr.min, 2)} … ${fmt(tr.max, 2)} deg ${at}${held ? " (what the dyno holding the speed absorbs)" : ""}`;
  thr._input.min = slider.min = tr.min;
  thr._input.max = slider.max = tr.max;
  sliderMin.textContent = fmt(tr.min, 0);
  sliderMax.textContent = `${fmt(tr.max, 0)}°`;
  const er = ls.ranges.engine_torque_nm;
  if (er)
    etorque.range.textContent = `allowed ${fmt(er.min, 1)} … ${fmt(er.max, 1)} Nm ${at} (engine envelope and what the dyno absorbs)`;
  emode._input.title = ls.engine_control || "start the session with engine control to use n/T and T/n";
}

/**
 * The controls. Returns `dyno`, `engine` and `throttle` (the nodes of each section), `dialog` (the
 * unload interlock, to mount) and `nudgeThrottle(deg)` (the keyboard's throttle steps).
 */
export function controlsPanel(store) {
  const { st } = store;
  const c = buildFields(st);
  const { mode, setpoint, load, thr, emode, etorque, slider } = c;
  const pairNote = el("div", { class: "muted small", id: "mode-pair" });
  const thrNote = el("div", { class: "muted small", id: "throttle-note" });
  const byCmd = {
    dyno_mode: mode,
    setpoint_rpm: setpoint,
    load_torque_nm: load,
    throttle_deg: thr,
    engine_mode: emode,
    engine_torque_nm: etorque,
  };
  let thrTimer = null,
    lastThrottle = null;
  const setThrottleShown = (v) => {
    thr._input.value = slider.value = v;
    lastThrottle = v;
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
  /** Every command control set to the server's demand `d` (at attach, and after a reset changed it). */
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
  const cmds = commander(store, {
    byCmd,
    onAccepted: (d) => {
      st.mode = d.dyno_mode;
      store.statusBar();
      mode._input.value = d.dyno_mode;
      emode._input.value = d.engine_mode;
      showMode();
    },
    onCancelled: () => {
      if (st.live && st.live.demand && st.live.demand.dyno_mode) showDemand(st.live.demand); // show what the bench does
      store.refresh();
    },
  });
  function setThrottle(v, { immediate = false } = {}) {
    const r = c.rangeOf("throttle_deg")();
    v = Math.max(r.min ?? 0, Math.min(r.max ?? 90, Math.round(v * 10) / 10));
    if (v === lastThrottle) return;
    setThrottleShown(v);
    setFieldError(thr, "");
    clearTimeout(thrTimer);
    if (immediate) cmds.send({ throttle_deg: v });
    else thrTimer = setTimeout(() => cmds.send({ throttle_deg: v }), 80);
  }
  bindInputs(c, { send: cmds.send, setThrottle, showMode, setThrottleShown, st });
  showMode();
  store.subscribe("state", (ls) => showRanges(c, ls));
  store.subscribe("demand", showDemand);
  store.subscribe("buttons", () => {
    const operating = st.running && !st.tripped;
    for (const f of [mode, setpoint, load, thr, emode, etorque]) f._input.disabled = !operating;
    slider.disabled = !operating;
    setpoint.apply.disabled = load.apply.disabled = etorque.apply.disabled = !operating;
    // the engine modes need the session's engine control; the throttle is the controller's in n/T and T/n
    emode._input.disabled = !operating || !(st.live && st.live.engine_control);
    if (emode._input.value !== "throttle") thr._input.disabled = slider.disabled = true;
  });
  store.subscribe("frame", ({ last }) => {
    // under engine control (n/T, T/n) the greyed throttle shows what the controller commands now
    const thrNow = last("throttle_command_deg");
    if (thrNow !== null && emode._input.value !== "throttle" && !st.tripped) setThrottleShown(Math.round(thrNow * 100) / 100);
  });
  store.subscribe("ending", () => {
    emode._input.value = "throttle";
    showMode();
  });
  store.subscribe("quiet", () => {
    clearTimeout(thrTimer);
    cmds.drop();
  });
  return {
    dyno: [mode, setpoint, load],
    engine: [emode, etorque, pairNote],
    throttle: [thr, thrNote],
    dialog: cmds.dialog,
    nudgeThrottle: (deg) => setThrottle(Number(slider.value) + deg),
  };
}

/** The controls' own events: Enter, change and Apply send; mode changes are bumpless. */
function bindInputs(c, { send, setThrottle, showMode, setThrottleShown, st }) {
  const { mode, setpoint, load, thr, emode, etorque, slider } = c;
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
    send(cmd);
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
    if (e === "throttle" && r.throttle_deg !== undefined) setThrottleShown(Math.round(r.throttle_deg * 10) / 10);
    showMode();
    send(cmd);
  });
  // Apply (or Enter) sends a numeric set-point once it is valid
  for (const [f, key] of [
    [etorque, "engine_torque_nm"],
    [setpoint, "setpoint_rpm"],
    [load, "load_torque_nm"],
  ]) {
    const apply = () => {
      if (!validateField(f)) send({ [key]: Number(f._input.value) });
    };
    f.apply.addEventListener("click", apply);
    f._input.addEventListener("keydown", (e) => {
      if (e.key === "Enter") apply();
    });
  }
}
