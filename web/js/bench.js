// Bench: the live console (session, e-stop, dyno, throttle, strip charts) and the batch bench-run form.
import { api, openStream, ApiError } from "./api.js";
import { el, $, fmt, buildForm, field, fieldValue, validateField, setFieldError, humanize, nest, toast } from "./ui.js";
import { StripChart, loadPlotly } from "./charts.js";
import { setStatus } from "./app.js";
import { batchSpecs, batchConfig } from "./forms.js";

const MODE_BY_CODE = { 0: "off", 1: "speed", 2: "torque" };
const SAVED = "enginebench.live";

export async function renderBench(root, { tab }) {
  const tabs = el("div", { class: "tabs", role: "tablist" },
    el("a", { href: "#/bench/live", role: "tab", class: tab === "live" ? "active" : "", "aria-selected": String(tab === "live"), text: "Live console" }),
    el("a", { href: "#/bench/batch", role: "tab", class: tab === "batch" ? "active" : "", "aria-selected": String(tab === "batch"), text: "Batch run" }));
  root.append(el("div", { class: "page-head" }, el("h1", { text: "Bench" }), tabs));
  return tab === "batch" ? renderBatch(root) : renderLive(root);
}

// ---------------------------------------------------------------------------------------
function renderLive(root) {
  const stats = (window.stats = { frames: 0, points: 0, speed: null, runId: null, status: "idle", dropped: 0, events: [] });
  const st = { runId: null, token: null, stream: null, leaseTimer: null, running: false, tripped: false, warn: false, limits: null, mode: null, rtf: null, reconnects: 0, lastT: null,
    lastSpeed: null, lastDynoTorque: null };

  // ---- setup (session config) ----
  const setup = buildForm([
    { path: "realtime_factor", label: "Real-time factor", unit: "×", type: "number", min: 0.1, max: 100, value: 1, step: 0.1 },
    { path: "max_duration_s", label: "Max. duration", unit: "s", type: "number", min: 0, minExclusive: true, max: 86400, value: 600 },
    { path: "initial.speed_rpm", label: "Initial speed", unit: "rpm", type: "number", min: 100, max: 8000, value: 2000, step: 50 },
    { path: "initial.throttle_deg", label: "Initial throttle", unit: "deg", type: "number", min: 0, max: 90, value: 5, step: 0.5 },
    { path: "dyno.ramp_rate_rpm_per_s", label: "Setpoint ramp", unit: "rpm/s", type: "number", min: 0, max: 100000, value: 0, help: "0 = step" },
    { path: "limits.overspeed_warning_rpm", label: "Overspeed warning", unit: "rpm", type: "number", min: 0, minExclusive: true, max: 10000, value: 5500, step: 50 },
    { path: "limits.overspeed_trip_rpm", label: "Overspeed trip", unit: "rpm", type: "number", min: 0, minExclusive: true, max: 10000, value: 6000, step: 50,
      check: (v) => v <= fieldValue(setup.byPath.get("limits.overspeed_warning_rpm")) ? "must be above the warning threshold" : "" },
    { path: "label", label: "Label", type: "text", value: "", maxLength: 200, placeholder: "optional" },
  ]);
  const startBtn = el("button", { class: "btn primary", id: "live-start", title: "Start a live session (S)", text: "Start session" });
  const stopBtn = el("button", { class: "btn", id: "live-stop", disabled: true, title: "End the session normally (X)", text: "Stop" });
  const sessionMsg = el("div", { class: "form-error", id: "session-msg", role: "alert" });
  const sessionInfo = el("div", { class: "session-info muted", id: "session-info", text: "No session running." });

  const estop = el("button", { class: "estop", id: "estop", disabled: true, title: "Emergency stop: throttle closed, fuel cut (Esc)",
    "aria-keyshortcuts": "Escape" }, el("span", { class: "estop-main", text: "EMERGENCY STOP" }), el("span", { class: "estop-sub", text: "Esc" }));

  // ---- operator controls ----
  const mode = field({ path: "dyno_mode", label: "Dyno mode", type: "select", value: "speed",
    options: [["speed", "Speed control"], ["torque", "Torque (load) control"], ["off", "Off (no load)"]] });
  const setpoint = field({ path: "setpoint_rpm", label: "Speed setpoint", unit: "rpm", type: "number", min: 0, max: 8000, value: 2000, step: 50 });
  const load = field({ path: "load_torque_nm", label: "Load torque", unit: "Nm", type: "number", min: -300, max: 300, value: 0, step: 1 });
  const thr = field({ path: "throttle_deg", label: "Throttle", unit: "deg", type: "number", min: 0, max: 90, value: 5, step: 0.1 });
  const slider = el("input", { type: "range", id: "throttle-slider", min: 0, max: 90, step: 0.1, value: 5, "aria-label": "Throttle slider [deg]" });
  thr.insertBefore(el("div", { class: "slider-row" }, el("span", { class: "muted", text: "0" }), slider, el("span", { class: "muted", text: "90°" })), thr._err);
  thr._input.id = "throttle-input";
  setpoint._input.id = "setpoint-input";
  mode._input.id = "mode-select";
  load._input.id = "load-input";
  const applySp = el("button", { class: "btn small", id: "apply-setpoint", text: "Apply" });
  const applyLoad = el("button", { class: "btn small", id: "apply-load", text: "Apply" });
  setpoint.querySelector(".input-row").append(applySp);
  load.querySelector(".input-row").append(applyLoad);
  const controls = [mode, setpoint, load, thr];
  const byCmd = { dyno_mode: mode, setpoint_rpm: setpoint, load_torque_nm: load, throttle_deg: thr };
  const showMode = () => {
    const m = mode._input.value;
    setpoint.hidden = m !== "speed";
    load.hidden = m !== "torque";
  };
  showMode();

  const controlPanel = el("section", { class: "panel controls", "aria-label": "Bench controls" },
    estop,
    el("h2", { text: "Session" }),
    el("details", { class: "setup", id: "session-setup", open: true }, el("summary", { text: "Session setup" }), setup.node, setup.formError),
    el("div", { class: "btn-row" }, startBtn, stopBtn),
    sessionMsg, sessionInfo,
    el("h2", { text: "Dynamometer" }), mode, setpoint, load,
    el("h2", { text: "Throttle" }), thr,
    el("div", { class: "kbd-help" },
      el("div", {}, el("kbd", { text: "Esc" }), " emergency stop"),
      el("div", {}, el("kbd", { text: "S" }), " start  ", el("kbd", { text: "X" }), " stop  ", el("kbd", { text: "L" }), " charts live"),
      el("div", {}, el("kbd", { text: "[" }), el("kbd", { text: "]" }), " throttle −/+ 1°  ", el("kbd", { text: "{" }), el("kbd", { text: "}" }), " ±5°")),
  );

  // ---- readouts + charts ----
  const readouts = el("div", { class: "readouts" });
  const tiles = {};
  for (const [k, label, unit, d] of [["speed_rpm", "Speed", "rpm", 0], ["engine_torque_nm", "Engine torque", "Nm", 1], ["dyno_torque_nm", "Dyno torque", "Nm", 1],
    ["throttle_deg", "Throttle", "deg", 2], ["dyno_current_a", "Dyno current", "A", 1], ["manifold_pressure_kpa", "Manifold", "kPa", 1]]) {
    const v = el("span", { class: "tile-v", id: `ro-${k}`, text: "—" });
    tiles[k] = { v, d };
    readouts.append(el("div", { class: "tile" }, el("span", { class: "tile-k", text: label }), v, el("span", { class: "tile-u", text: unit })));
  }
  const liveBtn = el("button", { class: "btn small live-btn", id: "charts-live", hidden: true, title: "Resume following live data (L)", text: "▶ Live" });
  const pausedNote = el("span", { class: "paused-note", id: "paused-note", hidden: true, text: "Charts paused (zoomed) — data keep recording" });
  const chartGrid = el("div", { class: "chart-grid" });
  const defs = [
    ["chart-speed", "Shaft speed", "speed [rpm]", [["speed_rpm", "rpm"], ["speed_setpoint_rpm", "rpm", "dot"]]],
    ["chart-torque", "Torques", "torque [Nm]", [["engine_torque_nm", "Nm"], ["dyno_torque_nm", "Nm"]]],
    ["chart-throttle", "Throttle", "throttle [deg]", [["throttle_command_deg", "deg", "dot"], ["throttle_deg", "deg"]]],
    ["chart-current", "Dyno armature current", "current [A]", [["dyno_current_a", "A"]]],
    ["chart-map", "Manifold pressure", "pressure [kPa]", [["manifold_pressure_kpa", "kPa"]]],
    ["chart-error", "Speed control error (speed mode only)", "error [rpm]", [["speed_error_rpm", "rpm"]]],
  ];
  const charts = [];
  const onPause = () => {
    const any = charts.some((c) => c.paused);
    liveBtn.hidden = !any;
    pausedNote.hidden = !any;
  };
  for (const [id, title, yTitle, chans] of defs) {
    const box = el("div", { class: "chart", id });
    chartGrid.append(box);
    charts.push(new StripChart(box, { title, yTitle, channels: chans.map(([name, unit, dash]) => ({ name, unit, dash })), onPauseChange: onPause, placeholder: "No data — start a session (S)" }));
  }
  const chartPanel = el("section", { class: "panel charts-panel", "aria-label": "Live charts" },
    el("div", { class: "charts-head" }, readouts, el("div", { class: "charts-tools" }, pausedNote, liveBtn)), chartGrid);
  root.append(el("div", { class: "bench-layout" }, controlPanel, chartPanel));

  // ---- banners / trip modal ----
  const banner = $("#banner");
  function showWarning(on, text) {
    if (st.tripped) return;
    st.warn = on;
    banner.hidden = !on;
    banner.className = "banner warn";
    banner.textContent = text || "";
  }
  function showTrip(reason) {
    if (st.tripped) return;
    st.tripped = true;
    banner.hidden = false;
    banner.className = "banner trip";
    banner.textContent = "OVERSPEED TRIP — " + (reason || "throttle closed, fuel cut, dyno braking");
    const ack = el("button", { class: "btn danger", id: "trip-ack", text: "Acknowledge" });
    const modal = el("div", { class: "modal-backdrop", id: "trip-modal" },
      el("div", { class: "modal trip", role: "alertdialog", "aria-modal": "true", "aria-labelledby": "trip-title" },
        el("h2", { id: "trip-title", text: "Overspeed trip" }),
        el("p", { text: reason || "The measured speed exceeded the trip threshold. The bench closed the throttle, cut fuel and braked the dyno." }),
        el("p", { class: "muted", text: "The session has ended. Acknowledge the trip before starting a new session." }),
        el("div", { class: "btn-row" }, ack)));
    ack.addEventListener("click", () => {
      modal.remove();
      st.tripped = false;
      banner.hidden = true;
      stats.tripAcknowledged = true;
      refreshButtons();
      startBtn.focus();
    });
    $("#modal-root").append(modal);
    ack.focus();
    refreshButtons();
  }

  function refreshButtons() {
    startBtn.disabled = st.running || st.tripped;
    stopBtn.disabled = !st.running;
    estop.disabled = !st.running;
    for (const c of controls) c._input.disabled = !st.running;
    slider.disabled = !st.running;
    applySp.disabled = applyLoad.disabled = !st.running;
    for (const f of setup.fields) f._input.disabled = st.running;
    const det = document.getElementById("session-setup");
    if (det) det.open = !st.running; // while running, the operator controls need the room
  }
  refreshButtons();

  function statusBar() {
    setStatus({ run: st.runId ? st.runId.slice(0, 8) : null, status: stats.status, mode: st.mode, rtf: st.rtf ? st.rtf + "×" : null,
      time: st.lastT === null ? null : st.lastT.toFixed(2) + " s", frames: stats.frames, dropped: stats.dropped });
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
    // the speed control error means nothing outside speed mode (the setpoint is stale there)
    const modes = f.channels.dyno_mode, err = f.channels.speed_error_rpm;
    const cols = modes && err ? { ...f.channels, speed_error_rpm: err.map((v, k) => (modes[k] === 1 ? v : null)) } : f.channels;
    for (const c of charts) c.push(f.t, cols);
    const ch = f.channels;
    const last = (k) => (ch[k] && ch[k].length ? ch[k][ch[k].length - 1] : null);
    for (const [k, t] of Object.entries(tiles)) { const v = last(k); if (v !== null) t.v.textContent = fmt(v, t.d); }
    stats.speed = last("speed_rpm");
    if (stats.speed !== null) st.lastSpeed = stats.speed;
    if (last("dyno_torque_nm") !== null) st.lastDynoTorque = last("dyno_torque_nm");
    const m = last("dyno_mode");
    if (m !== null) st.mode = MODE_BY_CODE[m] || m;
    const meas = ch.speed_measured_rpm ? Math.max(...ch.speed_measured_rpm.filter((x) => x !== null)) : null;
    if (st.limits && meas !== null) {
      if (meas >= st.limits.overspeed_warning_rpm && !st.warn) showWarning(true, `Overspeed warning: measured speed ${meas.toFixed(0)} rpm is above ${st.limits.overspeed_warning_rpm} rpm (trip at ${st.limits.overspeed_trip_rpm} rpm)`);
      else if (meas < st.limits.overspeed_warning_rpm - 50 && st.warn) showWarning(false);
    }
    statusBar();
  }
  function onEvent(ev) {
    stats.events.push(ev);
    const kind = ev.kind || ev.event;
    if (kind === "trip") st.stopping = true; // stop sending commands at once
    if (kind === "overspeed_warning") showWarning(true, `Overspeed warning at ${fmt(ev.time_s, 2)} s: ${ev.message || "measured speed above the warning threshold"}`);
    else if (kind === "trip") {
      const limit = st.limits ? ` above the ${st.limits.overspeed_trip_rpm} rpm trip threshold` : "";
      showTrip(`measured speed${limit} at ${fmt(ev.time_s, 2)} s: throttle closed, fuel cut, dyno braking`);
    }
    else if (kind === "emergency_stop") toast("Emergency stop executed", "bad");
    else if (kind === "unattended_stop") toast("Session stopped: nobody held the control lease", "bad");
    else if (kind === "current_clamp" || kind === "voltage_clamp") {
      toast(`Dyno at its ${kind === "current_clamp" ? "current" : "voltage"} limit at ${fmt(ev.time_s, 2)} s: it cannot hold the ${st.mode === "torque" ? "load" : "speed setpoint"}`, "bad");
    }
  }
  async function onEnd(end) {
    stats.status = end.status;
    await finished(end.status);
  }
  async function finished(status) {
    const id = st.runId;
    st.running = false;
    clearInterval(st.leaseTimer);
    sessionStorage.removeItem(SAVED);
    if (st.stream) { st.stream.close(); st.stream = null; }
    stats.status = status;
    let reason = "";
    try { const run = await api.getRun(id); reason = run.reason; } catch { /* keep going */ }
    if (status === "tripped") showTrip(reason);
    sessionInfo.replaceChildren(`Session ${id.slice(0, 8)} ended: `, el("strong", { text: status }), reason ? ` — ${reason}. ` : ". ",
      el("a", { href: `#/runs/${id}`, text: "Open run" }));
    refreshButtons();
    statusBar();
  }
  function connect() {
    st.stream = openStream(st.runId, {
      onFrame, onEvent, onEnd,
      onOpen: () => { st.reconnects = 0; },
      onClose: async (info) => {
        if (info.byClient || info.ended || !st.running) return;
        // unexpected close: check whether the run is still live, then reconnect and backfill
        try {
          const run = await api.getRun(st.runId);
          if (!["queued", "running"].includes(run.status)) return finished(run.status);
        } catch { /* retry below */ }
        if (++st.reconnects > 5) { sessionMsg.textContent = "The live stream was lost; reload the page to reconnect."; return; }
        setTimeout(async () => { if (st.running) { await backfill(st.lastT); connect(); } }, 500 * st.reconnects);
      },
    });
  }
  async function backfill(t0, runId = st.runId) {
    try {
      const names = [...new Set(charts.flatMap((c) => c.channels.map((x) => x.name)).concat(["dyno_mode", "speed_measured_rpm"]))];
      const sig = await api.signals(runId, { channels: names, t0: t0 ?? undefined, maxPoints: 3000 });
      if (sig.t.length) onFrame({ t: sig.t, channels: sig.channels, dropped: stats.dropped, status: stats.status });
    } catch { /* the stream fills in */ }
  }

  function renewLease() {
    api.lease(st.runId, st.token).then((l) => { st.token = l.token; saveSession(); })
      .catch((e) => { sessionMsg.textContent = `Control lease: ${humanize(e)}`; });
  }
  function saveSession() { sessionStorage.setItem(SAVED, JSON.stringify({ id: st.runId, token: st.token, limits: st.limits, rtf: st.rtf })); }

  async function attach(run, token) {
    st.runId = run.id; stats.runId = run.id; st.running = true; st.stopping = false; st.token = token;
    st.limits = run.config.limits; st.rtf = run.config.realtime_factor;
    stats.status = run.status;
    const l = await api.lease(run.id, token);
    st.token = l.token;
    saveSession();
    st.leaseTimer = setInterval(renewLease, Math.max(2000, (l.expires_in_s * 1000) / 3));
    const d = (run.live && run.live.demand) || { throttle_deg: run.config.initial.throttle_deg, dyno_mode: run.config.dyno.mode, setpoint_rpm: run.config.dyno.setpoint_rpm, load_torque_nm: 0 };
    thr._input.value = slider.value = d.throttle_deg;
    lastThrottle = d.throttle_deg;
    mode._input.value = d.dyno_mode; setpoint._input.value = d.setpoint_rpm; load._input.value = d.load_torque_nm;
    st.mode = d.dyno_mode;
    showMode();
    sessionInfo.replaceChildren("Session ", el("a", { href: `#/runs/${run.id}`, text: run.id.slice(0, 8) }), ` running at ${st.rtf}× real time.`);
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
    if (validateField(setpoint)) {
      // the setpoint matters only in speed mode; elsewhere a stale invalid entry is reset
      if (mode._input.value === "speed") { sessionMsg.textContent = `Speed setpoint: ${setpoint._err.textContent}`; return; }
      setpoint._input.value = 2000;
      setFieldError(setpoint, "");
    }
    cfg.dyno = { ...cfg.dyno, mode: mode._input.value, setpoint_rpm: Number(setpoint._input.value) };
    startBtn.disabled = true;
    try {
      const created = await api.createRun(cfg);
      for (const c of charts) c.clear();
      Object.assign(stats, { frames: 0, points: 0, speed: null, dropped: 0, events: [], tripAcknowledged: false });
      st.lastT = null;
      for (const t of Object.values(tiles)) t.v.textContent = "—";
      const run = await api.getRun(created.id);
      await attach(run, null);
      toast("Live session started", "ok");
    } catch (e) {
      if (e instanceof ApiError && e.field && !setup.showApiError(e)) sessionMsg.textContent = humanize(e);
      else if (!(e instanceof ApiError && e.field)) sessionMsg.textContent = humanize(e);
      st.running = false;
      refreshButtons();
    }
  }
  async function stop() {
    if (!st.running) return;
    st.stopping = true;
    clearTimeout(thrTimer); queued = null;
    try { await api.stop(st.runId, st.token); } catch (e) { st.stopping = false; sessionMsg.textContent = humanize(e); }
  }
  async function emergencyStop() {
    if (!st.running) return;
    st.stopping = true; // nothing queued may reach the bench after the e-stop
    clearTimeout(thrTimer); queued = null;
    estop.classList.add("fired");
    try { await api.estop(st.runId, st.token); toast("Emergency stop sent", "bad"); } catch (e) { st.stopping = false; sessionMsg.textContent = `Emergency stop failed: ${humanize(e)}`; }
  }

  // ---- commands ----
  let sending = null, queued = null;
  async function command(cmd) {
    if (!st.running || st.tripped || st.stopping) return;
    for (const k of Object.keys(cmd)) if (byCmd[k]) setFieldError(byCmd[k], "");
    if (sending) { queued = { ...(queued || {}), ...cmd }; return; }
    sending = api.command(st.runId, st.token, cmd)
      .then((d) => { st.mode = d.dyno_mode; statusBar(); })
      .catch((e) => {
        const target = byCmd[e.field] || (e.field === "X-Lease-Token" ? null : byCmd[Object.keys(cmd)[0]]);
        if (target) setFieldError(target, humanize(e)); else sessionMsg.textContent = humanize(e);
      })
      .finally(() => { sending = null; if (queued) { const q = queued; queued = null; command(q); } });
  }
  let thrTimer = null, lastThrottle = null;
  function setThrottle(v, { immediate = false } = {}) {
    v = Math.max(0, Math.min(90, Math.round(v * 10) / 10));
    if (v === lastThrottle) return;
    lastThrottle = v;
    slider.value = v; thr._input.value = v;
    setFieldError(thr, "");
    clearTimeout(thrTimer);
    if (immediate) command({ throttle_deg: v });
    else thrTimer = setTimeout(() => command({ throttle_deg: v }), 80);
  }
  slider.addEventListener("input", () => setThrottle(Number(slider.value)));
  thr._input.addEventListener("keydown", (e) => { if (e.key === "Enter") { e.preventDefault(); if (!validateField(thr)) setThrottle(Number(thr._input.value), { immediate: true }); } });
  thr._input.addEventListener("change", () => { if (!validateField(thr)) setThrottle(Number(thr._input.value), { immediate: true }); });
  mode._input.addEventListener("change", () => {
    // bumpless: speed control holds the present speed, torque control the present dyno torque;
    // the operator then moves the setpoint or the load from there
    const m = mode._input.value;
    const cmd = { dyno_mode: m };
    if (m === "speed" && st.lastSpeed !== null) setpoint._input.value = Math.min(8000, Math.max(0, Math.round(st.lastSpeed / 10) * 10));
    if (m === "torque" && st.lastDynoTorque !== null) load._input.value = Math.min(300, Math.max(-300, Math.round(st.lastDynoTorque * 10) / 10));
    showMode();
    if (m === "speed" && !validateField(setpoint)) cmd.setpoint_rpm = Number(setpoint._input.value);
    if (m === "torque" && !validateField(load)) cmd.load_torque_nm = Number(load._input.value);
    command(cmd);
  });
  const applySetpoint = () => { if (!validateField(setpoint)) command({ setpoint_rpm: Number(setpoint._input.value) }); };
  const applyLoadTorque = () => { if (!validateField(load)) command({ load_torque_nm: Number(load._input.value) }); };
  applySp.addEventListener("click", applySetpoint);
  applyLoad.addEventListener("click", applyLoadTorque);
  setpoint._input.addEventListener("keydown", (e) => { if (e.key === "Enter") applySetpoint(); });
  load._input.addEventListener("keydown", (e) => { if (e.key === "Enter") applyLoadTorque(); });
  startBtn.addEventListener("click", start);
  stopBtn.addEventListener("click", stop);
  estop.addEventListener("click", emergencyStop);
  liveBtn.addEventListener("click", () => charts.forEach((c) => c.live()));

  function onKey(e) {
    if (e.key === "Escape") {
      if (st.running) { e.preventDefault(); emergencyStop(); }
      return;
    }
    const t = e.target;
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    if (t && (t.tagName === "INPUT" && t.type !== "range" || t.tagName === "SELECT" || t.tagName === "TEXTAREA")) return;
    const cur = Number(slider.value);
    if (e.key === "s" || e.key === "S") { e.preventDefault(); start(); }
    else if (e.key === "x" || e.key === "X") { e.preventDefault(); stop(); }
    else if (e.key === "l" || e.key === "L") { e.preventDefault(); charts.forEach((c) => c.live()); }
    else if (st.running && e.key === "]") setThrottle(cur + 1);
    else if (st.running && e.key === "[") setThrottle(cur - 1);
    else if (st.running && e.key === "}") setThrottle(cur + 5);
    else if (st.running && e.key === "{") setThrottle(cur - 5);
  }
  document.addEventListener("keydown", onKey);

  // ---- charts + flush loop ----
  let flushTimer = null;
  (async () => {
    await loadPlotly();
    await Promise.all(charts.map((c) => c.init()));
    stats.chartsReady = true;
    flushTimer = setInterval(() => { for (const c of charts) c.flush(); }, 100);
    // a session this tab started before a reload: reattach (lease renewal with the saved token)
    const saved = JSON.parse(sessionStorage.getItem(SAVED) || "null");
    if (saved && saved.id) {
      try {
        const run = await api.getRun(saved.id);
        if (run.status === "running") { await backfill(undefined, run.id); await attach(run, saved.token); }
        else sessionStorage.removeItem(SAVED);
      } catch { sessionStorage.removeItem(SAVED); }
    }
    if (!st.running) await listOtherSessions();
  })();

  // live sessions this tab did not start (another tab, a script): take control or stop them
  async function listOtherSessions() {
    let list;
    try { list = await api.listRuns({ kind: "live", status: "running", limit: 20, sort: "-created_at" }); } catch { return; }
    if (!list.items.length || st.running) return;
    const rows = list.items.map((r) => {
      const take = el("button", { class: "btn small", text: "Take control", title: "Attach this console (needs the control lease to be free)" });
      const end = el("button", { class: "btn small", text: "Stop", title: "End the session normally (allowed while nobody holds the lease)" });
      const msg = el("div", { class: "form-error" });
      take.addEventListener("click", async () => {
        msg.textContent = "";
        let lease;
        try { lease = await api.lease(r.id, null); } catch (e) { msg.textContent = humanize(e); return; } // someone else controls it
        try { const run = await api.getRun(r.id); await backfill(undefined, r.id); await attach(run, lease.token); }
        catch (e) { st.running = false; refreshButtons(); msg.textContent = humanize(e); }
      });
      end.addEventListener("click", async () => {
        msg.textContent = "";
        try { await api.stop(r.id, null); li.remove(); } catch (e) { msg.textContent = humanize(e); }
      });
      const li = el("li", {}, el("a", { href: `#/runs/${r.id}`, text: r.label || r.id.slice(0, 8) }),
        el("span", { class: "muted", text: ` started ${new Date(r.created_at).toLocaleTimeString()} ` }), take, " ", end, msg);
      return li;
    });
    sessionInfo.replaceChildren(el("div", { text: `${list.items.length} live session(s) running without this console:` }),
      el("ul", { class: "run-list", id: "other-sessions" }, rows));
  }
  stats.chartPoints = () => charts.map((c) => c.pointCount());

  return () => {
    document.removeEventListener("keydown", onKey);
    clearInterval(flushTimer);
    clearInterval(st.leaseTimer);
    if (st.stream) st.stream.close();
    const m = $("#trip-modal"); if (m) m.remove();
    banner.hidden = true;
  };
}

// ---------------------------------------------------------------------------------------
function renderBatch(root) {
  const form = buildForm(batchSpecs());
  const runBtn = el("button", { class: "btn primary", id: "batch-run", type: "submit", text: "Run bench test", title: "Submit (Ctrl+Enter)" });
  const msg = el("div", { class: "form-error", id: "batch-msg", role: "alert" });
  const recent = el("div", { id: "batch-recent" });
  const formEl = el("form", { class: "panel batch-form", novalidate: true, id: "batch-form" },
    el("h2", { text: "Batch bench run" }),
    el("p", { class: "muted", text: "Simulates the bench at full speed (1 kHz) with the chosen throttle signal and dyno mode. Opens the run view with progress and cancel." }),
    form.node, form.formError, msg, el("div", { class: "btn-row" }, runBtn, el("span", { class: "muted", text: "Ctrl+Enter submits" })));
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
      if (err.field) form.showApiError(err); else msg.textContent = humanize(err);
    } finally { runBtn.disabled = false; }
  });
  formEl.addEventListener("keydown", (e) => { if (e.key === "Enter" && (e.ctrlKey || e.metaKey)) { e.preventDefault(); formEl.requestSubmit(); } });
  root.append(el("div", { class: "batch-layout" }, formEl, el("section", { class: "panel" }, el("h2", { text: "Recent bench runs" }), recent)));
  api.listRuns({ kind: "bench", limit: 8, sort: "-created_at" }).then((list) => {
    if (!list.items.length) { recent.append(el("p", { class: "muted", text: "No bench runs yet." })); return; }
    recent.append(el("ul", { class: "run-list" }, list.items.map((r) => el("li", {},
      el("a", { href: `#/runs/${r.id}`, text: r.label || r.id.slice(0, 8) }), " ", el("span", { class: `badge st-${r.status}`, text: r.status }),
      el("span", { class: "muted", text: ` ${fmt(r.sim_duration_s, 1)} s` })))));
  }).catch((e) => recent.append(el("p", { class: "form-error", text: humanize(e) })));
  return null;
}
