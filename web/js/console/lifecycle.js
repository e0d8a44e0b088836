// A session's life in this console: start (POST /runs from the start form), attach (take the lease,
// poll GET /live, open the stream), stop, the emergency stop (also the app shell's, "eb:estop"), and
// the end (the run's status and reason, the controls back to their start). Its buttons are here.
import { api, ApiError } from "../api.js";
import { el, humanize, toast } from "../ui.js";
import { held, sessionEnding } from "../session.js";
import { sessionStream } from "./stream.js";

function sessionButtons() {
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
  return { startBtn, stopBtn, estop };
}

/** The demand a run starts with, when the server has none yet: its start configuration. */
const configDemand = (run) => ({
  throttle_deg: run.config.initial.throttle_deg,
  dyno_mode: run.config.dyno.mode,
  setpoint_rpm: run.config.dyno.setpoint_rpm,
  load_torque_nm: 0,
  engine_mode: run.config.engine_control ? run.config.engine_control.mode : "throttle",
});

/** Stop and the emergency stop (the console's button and the app shell's "eb:estop"): nothing queued is sent after them. */
function stopping(store, estop) {
  const { st } = store;
  async function stop() {
    if (!st.running) return;
    st.stopping = true;
    sessionEnding(st.runId); // no lease renewal races the end
    store.emit("quiet");
    try {
      await api.stop(st.runId, st.token);
    } catch (e) {
      st.stopping = false;
      store.sessionMsg.textContent = humanize(e);
    }
  }
  function quietForEstop() {
    st.stopping = true;
    st.estopSent = true; // nothing queued may reach the bench after the e-stop
    store.emit("quiet");
  }
  const onShellEstop = (e) => {
    if (e.detail && e.detail.id === st.runId) quietForEstop();
  };
  async function emergencyStop() {
    if (!st.running) return;
    quietForEstop();
    estop.classList.add("fired");
    try {
      await api.estop(st.runId, st.token);
      toast("Emergency stop sent", "bad");
    } catch (e) {
      st.stopping = false;
      store.sessionMsg.textContent = `Emergency stop failed: ${humanize(e)}`;
    }
  }

  window.addEventListener("eb:estop", onShellEstop);
  return { stop, emergencyStop, dispose: () => window.removeEventListener("eb:estop", onShellEstop) };
}

/**
 * The session's life. `form` is the start form (start.js), `names()` the channels a backfill asks for.
 * Returns the buttons (`startBtn`, `stopBtn`, `estop`), `start()`, `stop()`, `attach(run, token)`,
 * `backfill(t0, runId)`, `showEnded(id)` and `dispose()`.
 */
export function sessionLife(store, { form, names }) {
  const { st, stats } = store;
  const { startBtn, stopBtn, estop } = sessionButtons();
  const stream = sessionStream(store, { names, finished });
  const { stop, emergencyStop, dispose: unbindShellEstop } = stopping(store, estop);

  async function finished(status) {
    const id = st.runId;
    st.running = false;
    st.tripped = false;
    clearInterval(st.stateTimer);
    held.clear();
    store.emit("ending"); // the next session starts in the mode its setup shows
    if (st.stream) {
      st.stream.close();
      st.stream = null;
    }
    stats.status = status;
    let reason = "",
      alarms;
    try {
      const run = await api.getRun(id);
      reason = run.reason;
      alarms = run.summary.alarms || [];
    } catch {
      /* keep going */
    }
    store.emit("ended", { status, alarms });
    store.sessionInfo.replaceChildren(
      `Session ${id.slice(0, 8)} ended: `,
      el("strong", { text: status }),
      reason ? ` — ${reason}. ` : ". ",
      el("a", { href: `#/runs/${id}`, text: "Open run" }),
    );
    store.refreshButtons();
    store.statusBar();
  }

  async function attach(run, token) {
    Object.assign(st, { runId: run.id, running: true, stopping: false, estopSent: false, token });
    stats.runId = run.id;
    st.rtf = run.config.realtime_factor;
    st.maxDurationS = run.config.max_duration_s;
    stats.status = run.status;
    const l = await api.lease(run.id, token);
    st.token = l.token;
    held.set({ id: st.runId, token: st.token, rtf: st.rtf });
    // the app shell's session bar renews the lease on every page (web/js/session.js)
    st.stateTimer = setInterval(store.refresh, 500);
    store.refresh();
    store.emit("demand", (run.live && run.live.demand) || configDemand(run));
    store.sessionInfo.replaceChildren(
      "Session ",
      el("a", { href: `#/runs/${run.id}`, text: run.id.slice(0, 8) }),
      ` running at ${st.rtf}× real time.`,
    );
    store.refreshButtons();
    store.statusBar();
    stream.connect();
  }

  async function start() {
    if (st.running || st.tripped) return;
    store.sessionMsg.textContent = "";
    const cfg = form.config();
    if (!cfg) return;
    startBtn.disabled = true;
    try {
      const created = await api.createRun(cfg);
      Object.assign(stats, { frames: 0, points: 0, speed: null, dropped: 0, events: [] });
      st.lastT = null;
      store.emit("newSession");
      const run = await api.getRun(created.id);
      await attach(run, null);
      toast("Live session started", "ok");
    } catch (e) {
      if (!(e instanceof ApiError && e.field && form.showError(e))) store.sessionMsg.textContent = humanize(e);
      st.running = false;
      store.refreshButtons();
    }
  }
  /** The session this tab started ended before the page attached to it: its data and how it ended, once stored. */
  async function showEnded(id) {
    held.clear();
    st.runId = stats.runId = id;
    await stream.backfill(undefined, id);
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
    store.refreshButtons();
  }

  startBtn.addEventListener("click", start);
  stopBtn.addEventListener("click", stop);
  estop.addEventListener("click", emergencyStop);
  store.subscribe("buttons", () => {
    startBtn.disabled = st.running;
    stopBtn.disabled = !st.running;
    estop.disabled = !st.running;
  });
  return {
    startBtn,
    stopBtn,
    estop,
    start,
    stop,
    attach,
    backfill: stream.backfill,
    showEnded,
    dispose() {
      unbindShellEstop();
      if (st.stream) st.stream.close();
      clearInterval(st.stateTimer);
    },
  };
}
