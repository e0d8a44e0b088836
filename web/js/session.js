// App-shell session bar: on every page while a live session runs it shows the server's state,
// the dyno mode, speed and open alarms, and offers the E-stop (also Esc).  It also keeps this
// tab's control lease alive, so leaving the Bench page changes nothing on the bench.
import { api } from "./api.js";
import { el, $, fmt } from "./ui.js";

const SAVED = "enginebench.live";
const POLL_MS = 1000;
const RENEW_MS = 5000;

/** The session this tab controls: {id, token, ...} in sessionStorage (survives reloads). */
export const held = {
  get: () => JSON.parse(sessionStorage.getItem(SAVED) || "null"),
  set: (v) => sessionStorage.setItem(SAVED, JSON.stringify(v)),
  clear: () => sessionStorage.removeItem(SAVED),
};

const current = { id: null, state: null, seenAt: 0 };

/** The console knows the session ends now (its sequence completed, its duration is up, it was stopped):
 *  no lease renewal may race that end (the server would answer 409 for a session that is gone). */
export function sessionEnding(id) {
  const saved = held.get();
  if (saved && saved.id === id && !saved.ending) held.set({ ...saved, ending: true });
}
/** The live session the bar shows ({id, state}); read by pages that need it. */
export const shownSession = () => ({ ...current });

export async function emergencyStop(id = current.id) {
  if (!id) return false;
  const saved = held.get();
  window.dispatchEvent(new CustomEvent("eb:estop", { detail: { id } })); // the console drops what it had queued
  await api.estop(id, saved && saved.id === id ? saved.token : null);
  poll();
  return true;
}

let bar = null;
async function poll() {
  try {
    // only running sessions are asked for their state: an ended one has none (409)
    const list = await api.listRuns({ kind: "live", status: "running", limit: 20, sort: "-created_at" });
    const saved = held.get();
    let mine = saved && list.items.find((r) => r.id === saved.id);
    if (saved && !mine) {
      // not listed as running: it ended, or the list shows its live state (tripped, safe); ask the session itself
      const own = await api.liveState(saved.id).catch(() => null);
      if (own && own.state !== "ended") mine = { id: saved.id };
      else held.clear();
    }
    const id = mine ? mine.id : list.items.length ? list.items[0].id : null;
    if (!id) return show(null);
    const st = await api.liveState(id);
    show(st.state === "ended" ? null : id, st); // ended a moment ago, not yet stored: no bar
  } catch {
    show(null); // the server is away, or the session ended a moment ago: look again next time
  }
}

function show(id, st) {
  current.id = id;
  current.state = st ? st.state : null;
  current.seenAt = id ? performance.now() : 0;
  document.body.classList.toggle("has-session", Boolean(id));
  if (!id) {
    bar.hidden = true;
    return;
  }
  bar.hidden = false;
  const open = st.alarms.filter((a) => !a.acknowledged_by).length;
  const trips = st.alarms.filter((a) => a.level === "trip" && !a.acknowledged_by).length;
  const d = st.demand;
  // in T/n the speed setpoint is the engine's, and the throttle is the controller's in n/T and T/n
  const mode =
    st.state === "safe"
      ? "safe state: throttle closed, fuel cut"
      : {
          speed: `speed control ${fmt(d.setpoint_rpm, 0)} rpm`,
          torque: `torque control ${fmt(d.load_torque_nm, 1)} Nm`,
          off: "dyno off",
        }[d.dyno_mode] || d.dyno_mode;
  const engine =
    {
      torque: `engine torque control ${fmt(d.engine_torque_nm, 1)} Nm (${st.mode_pair})`,
      speed: `engine speed control ${fmt(d.setpoint_rpm, 0)} rpm (${st.mode_pair})`,
    }[d.engine_mode] || `throttle ${fmt(d.throttle_deg, 1)}°`;
  const speed = st.readouts.speed_rpm;
  const stateText =
    st.state === "safe" ? `SAFE STATE (${st.safe_cause === "e_stopped" ? "e-stop" : "trip"})` : st.state.toUpperCase();
  bar.className = `session-bar sess-${st.state}`;
  bar.replaceChildren(
    el("span", { class: `sess-state st-${st.state}`, id: "sess-state", text: stateText }),
    el(
      "span",
      { class: "sess-item" },
      el("span", { class: "sb-k", text: "Session " }),
      el("a", { href: "#/bench/live", id: "sess-link", text: id.slice(0, 8) }),
    ),
    el(
      "span",
      { class: "sess-item" },
      el("span", { class: "sb-k", text: "Mode " }),
      el("span", { id: "sess-mode", text: st.state === "safe" ? mode : `${mode}, ${engine}` }),
    ),
    el(
      "span",
      { class: "sess-item" },
      el("span", { class: "sb-k", text: "Speed " }),
      el("span", { id: "sess-speed", text: speed === undefined ? "—" : `${fmt(Math.abs(speed) < 1e-3 ? 0 : speed, 0)} rpm` }),
    ),
    el(
      "span",
      { class: `sess-item ${trips ? "bad" : open ? "warn" : ""}` },
      el("span", { class: "sb-k", text: "Alarms " }),
      el("span", { id: "sess-alarms", text: `${open} open / ${st.alarms.length}` }),
    ),
    el("span", { class: "sb-spacer" }),
    estopButton(),
  );
}

function estopButton() {
  const b = el(
    "button",
    {
      class: "estop small",
      id: "sess-estop",
      title: "Emergency stop: throttle closed, fuel cut, dyno off (Esc)",
      "aria-keyshortcuts": "Escape",
    },
    el("span", { class: "estop-main", text: "E-STOP" }),
    el("span", { class: "estop-sub", text: "Esc" }),
  );
  b.disabled = current.state === "ended";
  b.addEventListener("click", () => emergencyStop().catch((e) => console.warn(e)));
  return b;
}

export function initSessionBar() {
  bar = $("#session-bar");
  poll();
  setInterval(poll, POLL_MS);
  // renew well within the lease (a third of its length), on every page
  const renew = async () => {
    let next = 250; // idle: look again soon, a session may have just started
    const saved = held.get();
    // only a session the last poll saw running (not long ago) is renewed: one that ended since is left alone
    const fresh = performance.now() - current.seenAt < 2 * POLL_MS;
    if (saved && saved.id && !saved.ending && saved.id === current.id && current.state !== "ended" && fresh) {
      try {
        const l = await api.lease(saved.id, saved.token);
        held.set({ ...saved, token: l.token });
        next = Math.max(300, Math.min(RENEW_MS, (l.expires_in_s * 1000) / 3));
      } catch (e) {
        // taken over by another operator (409) or refused: this tab no longer holds the lease, so it stops renewing
        if (e && (e.status === 409 || e.status === 403)) held.clear();
      }
    }
    setTimeout(renew, next);
  };
  setTimeout(renew, 300);
  document.addEventListener("keydown", (e) => {
    if (e.key !== "Escape" || !current.id || !["running", "paused", "safe"].includes(current.state)) return;
    if (document.querySelector(".modal-backdrop")) return; // Esc closes a dialog first
    e.preventDefault();
    emergencyStop().catch((err) => console.warn(err));
  });
}
