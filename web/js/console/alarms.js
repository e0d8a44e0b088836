// Alarms and the safe state they lead to: the session's state line, the safe-state panel with its
// reset, the page banner (the trip, or the latest active alarm) and the alarm list with its
// acknowledgement. All of it is drawn from the server's state in the store.
import { el, $, fmt, ackText, ackTitle, breakable } from "../ui.js";

const COLUMNS = ["Time [s]", "Limit", "Channel", "Level", "Value", "Limit value", "Reaction", "Cleared [s]", "Acknowledged"];
const RESET_TITLE = "Acknowledge the alarms and return from the safe state to running";

function alarmRow(x) {
  return el(
    "tr",
    { class: `lvl-${x.level} ${x.acknowledged_by ? "" : "unacked"}` },
    el("td", { text: fmt(x.time_s, 3) }),
    el("td", {}, breakable(x.limit)),
    el("td", {}, breakable(x.channel)),
    el("td", {}, breakable(x.level)),
    el("td", { text: `${fmt(x.value, 1)} ${x.unit}` }),
    el("td", { text: x.limit_value === null ? `— (by ${x.by})` : `${x.limit_value} ${x.unit}` }),
    el("td", {}, breakable(x.reaction)),
    el("td", { text: x.cleared_time_s === null ? "active" : fmt(x.cleared_time_s, 3) }),
    el("td", { text: ackText(x), title: ackTitle(x) }),
  );
}

/** The banner: the safe state's cause, or the latest alarm that is neither acknowledged nor cleared. */
function showBanner(banner, ls) {
  if (ls.state === "safe") {
    banner.hidden = false;
    banner.className = "banner trip";
    banner.textContent = `SAFE STATE — ${ls.safe_cause === "e_stopped" ? "emergency stop" : "trip"}: ${ls.safe_detail}`;
    return;
  }
  const active = ls.alarms.filter((x) => !x.acknowledged_by && x.cleared_time_s === null);
  const last = active[active.length - 1];
  banner.hidden = !last;
  banner.className = "banner warn";
  banner.textContent = last
    ? `${last.limit} ${last.level} at ${fmt(last.time_s, 2)} s: ${fmt(last.value, 1)} ${last.unit} beyond ${last.limit_value} ${last.unit}`
    : "";
}

/**
 * Returns `stateLine`, `safeBox`, `ackBtn` (for the session panel), `panel` (the alarm list) and
 * `banner` (the app shell's banner, hidden again by `dispose`).
 */
export function alarmsPanel(store) {
  const { st } = store;
  const banner = $("#banner");
  const stateLine = el("div", { class: "session-info", id: "live-state", text: "" });
  const ackBtn = el("button", { class: "btn small", id: "alarm-ack", disabled: true, text: "Acknowledge alarms" });
  const resetBtn = el("button", {
    class: "btn danger",
    id: "live-reset",
    disabled: true,
    title: RESET_TITLE,
    text: "Acknowledge & reset",
  });
  const safeBox = el("div", { class: "safe-panel", id: "safe-panel", hidden: true });
  const alarmBody = el("tbody");
  const panel = el(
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
          COLUMNS.map((h) => el("th", { text: h })),
        ),
      ),
      alarmBody,
    ),
    el("p", { class: "muted small", id: "alarm-empty", text: "No alarms." }),
  );
  function renderAlarms(alarms) {
    $("#alarm-empty", panel).hidden = alarms.length > 0;
    alarmBody.replaceChildren(...alarms.slice().reverse().map(alarmRow));
    ackBtn.disabled = !st.running || !alarms.some((x) => !x.acknowledged_by);
  }
  function renderSafe(ls) {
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
  }
  store.subscribe("state", (ls) => {
    const safe = ls.state === "safe";
    stateLine.replaceChildren(
      "State: ",
      el("strong", { class: `badge st-${ls.state}`, text: safe ? "safe state" : ls.state }),
      ls.state === "paused" ? " — demand held" : "",
    );
    safeBox.hidden = !safe;
    if (safe) renderSafe(ls);
    showBanner(banner, ls);
    renderAlarms(ls.alarms);
  });
  store.subscribe("buttons", () => {
    const tailLeft = st.live && st.live.state === "safe" && !st.live.tail_done;
    resetBtn.disabled = !(st.running && st.live && st.live.state === "safe") || tailLeft;
    resetBtn.title = tailLeft
      ? `The coast-down tail is still being recorded: ${fmt(st.live.tail_remaining_s, 1)} s left`
      : RESET_TITLE;
  });
  store.subscribe("ended", ({ status, alarms }) => {
    if (alarms) renderAlarms(alarms);
    banner.hidden = true;
    safeBox.hidden = true;
    stateLine.replaceChildren("State: ", el("strong", { class: `badge st-${status}`, text: `ended (${status})` }));
  });
  ackBtn.addEventListener("click", () => store.action("acknowledge"));
  resetBtn.addEventListener("click", () => store.action("reset", { acknowledge: true }));
  return { stateLine, safeBox, ackBtn, panel, dispose: () => (banner.hidden = true) };
}
