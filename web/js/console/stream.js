// The session's data stream: frames (samples of every channel), events (alarms, trips, the lease
// taken over) and the end message over the WebSocket, with reconnection and a backfill of what was
// missed (GET /signals). Frames go to the store's "frame" topic; events that change the server's
// state refresh it.
import { api, openStream } from "../api.js";
import { toast } from "../ui.js";
import { sessionEnding } from "../session.js";

const MODE_BY_CODE = { 0: "off", 1: "speed", 2: "torque" };
const REFRESHING = ["alarm", "alarm_cleared", "trip", "emergency_stop", "state", "limit_change", "acknowledge", "sequence"];

function onFrame(store, f) {
  const { st, stats } = store;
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
  const ch = f.channels;
  const last = (k) => (ch[k] && ch[k].length ? ch[k][ch[k].length - 1] : null);
  stats.speed = last("speed_rpm");
  if (stats.speed !== null) st.lastSpeed = stats.speed;
  if (last("dyno_torque_nm") !== null) st.lastDynoTorque = last("dyno_torque_nm");
  store.emit("frame", { t: f.t, channels: cols, last });
  const m = last("dyno_mode");
  if (m !== null) st.mode = MODE_BY_CODE[m] || m;
  store.statusBar();
}

function onEvent(store, ev) {
  const { st, stats } = store;
  stats.events.push(ev);
  const kind = ev.kind || ev.event;
  if (kind === "trip" || kind === "emergency_stop") st.stopping = true; // stop sending commands at once
  if (kind === "emergency_stop") toast("Emergency stop executed: safe state", "bad");
  else if (kind === "trip") toast(`Trip: ${ev.message}`, "bad");
  else if (kind === "lease_takeover") {
    toast(ev.message, "bad");
    store.sessionMsg.textContent = ev.message;
  } else if (kind === "unattended_stop") toast("Session stopped: nobody held the control lease", "bad");
  if (kind === "sequence" && /^sequence completed/.test(ev.message || "")) sessionEnding(st.runId); // the session ends with it
  if (REFRESHING.includes(kind)) store.refresh();
}

/**
 * The stream of the store's session. `names()` are the channels a backfill asks for; `finished(status)`
 * runs when the session ended. Returns `connect()` and `backfill(t0, runId)`.
 */
export function sessionStream(store, { names, finished }) {
  const { st, stats } = store;
  async function backfill(t0, runId = st.runId) {
    try {
      const sig = await api.signals(runId, { channels: names(), t0: t0 ?? undefined, maxPoints: 3000 });
      if (sig.t.length) onFrame(store, { t: sig.t, channels: sig.channels, dropped: stats.dropped, status: stats.status });
    } catch {
      /* the stream fills in */
    }
  }
  async function onClose(info) {
    if (info.byClient || info.ended || !st.running) return;
    // unexpected close: check whether the run is still live, then reconnect and backfill
    try {
      const run = await api.getRun(st.runId);
      if (!["queued", "running"].includes(run.status)) return finished(run.status);
    } catch {
      /* retry below */
    }
    if (++st.reconnects > 5) {
      store.sessionMsg.textContent = "The live stream was lost; reload the page to reconnect.";
      return;
    }
    setTimeout(async () => {
      if (st.running) {
        await backfill(st.lastT);
        connect();
      }
    }, 500 * st.reconnects);
  }
  function connect() {
    st.stream = openStream(st.runId, {
      onFrame: (f) => onFrame(store, f),
      onEvent: (ev) => onEvent(store, ev),
      onEnd: async (end) => {
        stats.status = end.status;
        await finished(end.status);
      },
      onOpen: () => {
        st.reconnects = 0;
      },
      onClose,
    });
  }
  return { connect, backfill };
}
