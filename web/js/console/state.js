// The live console's one client-side store: the server's session state (GET /live) as last seen, the
// session this console holds (run id, lease token, stream), the test hooks on `window.stats`, and a
// small publish/subscribe so the console's panels redraw from it. Every panel reads the session from
// here; none keeps a copy of its own. Topics: "state" (a new GET /live document), "buttons" (what is
// enabled changed), "demand" (the server set the demand), "frame" (stream samples), "ending" and "ended" (the
// session ends: at once, and once its run is read), "newSession" (a fresh session starts), "quiet" (send nothing more), "action" (a
// live action is on its way).
import { api } from "../api.js";
import { el, humanize } from "../ui.js";
import { setStatus } from "../app.js";

export function createStore() {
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
  const topics = new Map();
  const store = {
    st,
    stats,
    /** Call `fn(...args)` on every `emit(topic, ...args)`; returns the unsubscribe. */
    subscribe(topic, fn) {
      if (!topics.has(topic)) topics.set(topic, []);
      topics.get(topic).push(fn);
      return () =>
        topics.set(
          topic,
          topics.get(topic).filter((f) => f !== fn),
        );
    },
    emit(topic, ...args) {
      for (const fn of topics.get(topic) || []) fn(...args);
    },
    refreshButtons: () => store.emit("buttons"),
    /** Render the server's state (GET /live); the page keeps no copy of its own. */
    setState(ls) {
      st.live = ls;
      st.ranges = ls.ranges;
      stats.state = ls.state;
      const safe = ls.state === "safe";
      st.tripped = safe;
      if (safe || ls.state === "ended") st.estopSent = false;
      else if (!st.estopSent) st.stopping = false; // an e-stop on its way keeps the console quiet until it lands
      store.emit("state", ls);
      store.refreshButtons();
    },
    async refresh() {
      if (!st.runId || !st.running) return;
      try {
        store.setState(await api.liveState(st.runId));
      } catch {
        /* the end message follows */
      }
    },
    /** A live action (acknowledge, reset, pause, limits...); its refusal is written into `msg`. */
    async action(action, body, msg = store.sessionMsg) {
      msg.textContent = "";
      try {
        store.emit("action", action);
        const ls = await api.liveAction(st.runId, st.token, action, body);
        store.setState(ls);
        if (action === "reset" && ls.demand && ls.demand.dyno_mode) store.emit("demand", ls.demand); // a reset sets its own demand
      } catch (e) {
        msg.textContent = humanize(e);
      }
    },
    statusBar() {
      setStatus({
        run: st.runId ? st.runId.slice(0, 8) : null,
        status: stats.status,
        mode: st.mode,
        rtf: st.rtf ? st.rtf + "×" : null,
        time: st.lastT === null ? null : st.lastT.toFixed(2) + " s",
        frames: stats.frames,
        dropped: stats.dropped,
      });
    },
    /** The session's message line (refusals, the lost stream, a takeover) and its info line (which session, how it ended). */
    sessionMsg: el("div", { class: "form-error", id: "session-msg", role: "alert" }),
    sessionInfo: el("div", { class: "session-info muted", id: "session-info", text: "No session running." }),
  };
  return store;
}
