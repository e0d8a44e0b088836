// The test limits and set-point ramps, editable live by the lease holder (each change is an event on
// the run). The table is redrawn from the server's state only when that changed and never while the
// operator's cursor is in it.
import { el, $ } from "../ui.js";

const RATES = [
  ["speed_rpm_per_s", "speed", "rpm/s"],
  ["torque_nm_per_s", "torque", "Nm/s"],
  ["throttle_deg_per_s", "throttle", "deg/s"],
];

function limitRow(store, lim, msg) {
  const num = (v, attrs = {}) => el("input", { type: "number", value: v, step: "any", style: "width: 64px", ...attrs });
  const warn = num(lim.warning),
    trip = num(lim.trip, lim.rig_limit === null ? {} : { max: lim.rig_limit, title: `rig limit ${lim.rig_limit} ${lim.unit}` });
  const delay = num(lim.delay_s, { min: 0, max: 60 });
  const react = el(
    "select",
    {},
    ["warn", "safe_state", "e_stop"].map((r) => el("option", { value: r, text: r, selected: r === lim.reaction })),
  );
  const apply = el("button", { class: "btn small", text: "Set", id: `limit-set-${lim.name}` });
  apply.addEventListener("click", async () => {
    msg.textContent = "";
    if (lim.rig_limit !== null && Number(trip.value) > lim.rig_limit) {
      msg.textContent = `${lim.name} trip: at most the rig limit ${lim.rig_limit} ${lim.unit}`;
      return;
    }
    const body = {
      name: lim.name,
      warning: Number(warn.value),
      trip: Number(trip.value),
      delay_s: Number(delay.value),
      reaction: react.value,
    };
    await store.action("limits", body, msg);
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
}

function rampsRow(store, ramps, msg) {
  const inputs = RATES.map(([k]) =>
    el("input", { type: "number", min: 0, max: 100000, step: "any", value: ramps[k], style: "width: 70px", name: `ramp-${k}` }),
  );
  const setRamps = el("button", { class: "btn small", id: "ramps-set", text: "Set ramps" });
  setRamps.addEventListener("click", () =>
    store.action("ramps", Object.fromEntries(RATES.map(([k], i) => [k, Number(inputs[i].value)])), msg),
  );
  return [
    el("div", { class: "muted small", text: "Set-point ramps (0 = step):" }),
    el(
      "div",
      { class: "btn-row" },
      ...RATES.flatMap(([, label, unit], i) => [el("span", { class: "small", text: `${label} [${unit}]` }), inputs[i]]),
      setRamps,
    ),
  ];
}

/** The limits editor (a collapsible panel); it follows the store's "state". */
export function limitsPanel(store) {
  const body = el("tbody");
  const msg = el("div", { class: "form-error", id: "limits-msg", role: "alert" });
  const node = el(
    "details",
    { class: "setup panel alarm-panel", id: "live-limits" },
    el("summary", { text: "Limits and ramps (live)" }),
    msg,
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
      body,
    ),
  );
  let shownKey = "";
  store.subscribe("action", () => (shownKey = "")); // the answer to an action is drawn even if it looks the same
  store.subscribe("state", (ls) => {
    const key = JSON.stringify([ls.limits, ls.ramps]);
    if (key === shownKey || node.contains(document.activeElement)) return; // never under the operator's cursor
    shownKey = key;
    body.replaceChildren(...ls.limits.map((lim) => limitRow(store, lim, msg)));
    $("#ramps-row", node).replaceChildren(...rampsRow(store, ls.ramps, msg));
  });
  return { node };
}
