// The live display's layout (tile channels, strip-chart channels, time window, y-axis locks), kept per
// browser in localStorage and checked on load, and the pickers that edit it.
import { el } from "./ui.js";
import { niceName } from "./charts.js";
import { MAX_WINDOW_S } from "./livebuffer.js";

const STORE = "enginebench.liveLayout.v1";
/** The time windows offered [s]: 10 s to 10 min. */
export const WINDOWS_S = [10, 30, 60, 120, 300, MAX_WINDOW_S];
export const MAX_TILES = 12,
  MAX_CHARTS = 8;

export const DEFAULT_LAYOUT = Object.freeze({
  windowS: 30,
  tiles: ["speed_rpm", "engine_torque_nm", "dyno_torque_nm", "throttle_deg", "dyno_current_a", "manifold_pressure_kpa"],
  charts: [
    ["speed_rpm", "speed_setpoint_rpm"],
    ["engine_torque_nm", "dyno_torque_nm"],
    ["throttle_command_deg", "throttle_deg"],
    ["dyno_current_a"],
    ["manifold_pressure_kpa"],
    ["speed_error_rpm"],
  ].map((channels) => ({ channels, yLock: null })),
});

const copy = (layout) => JSON.parse(JSON.stringify(layout));

/** The stored layout, with channels the server does not stream dropped; the default if none or unreadable. */
export function loadLayout(known) {
  let raw;
  try {
    raw = JSON.parse(localStorage.getItem(STORE) || "null");
  } catch {
    raw = null;
  }
  const out = copy(DEFAULT_LAYOUT);
  if (!raw || typeof raw !== "object") return out;
  if (WINDOWS_S.includes(raw.windowS)) out.windowS = raw.windowS;
  const ok = (n) => typeof n === "string" && known.has(n);
  if (Array.isArray(raw.tiles)) {
    const tiles = raw.tiles.filter(ok).slice(0, MAX_TILES);
    if (tiles.length) out.tiles = tiles;
  }
  if (Array.isArray(raw.charts)) {
    const charts = raw.charts
      .filter((c) => c && Array.isArray(c.channels))
      .slice(0, MAX_CHARTS)
      .map((c) => ({
        channels: [...new Set(c.channels.filter(ok))],
        yLock:
          Array.isArray(c.yLock) && c.yLock.length === 2 && c.yLock.every(Number.isFinite) && c.yLock[0] < c.yLock[1]
            ? c.yLock
            : null,
      }))
      .filter((c) => c.channels.length);
    if (charts.length) out.charts = charts;
  }
  return out;
}

export function saveLayout(layout) {
  localStorage.setItem(STORE, JSON.stringify(layout));
}
export function clearLayout() {
  localStorage.removeItem(STORE);
  return copy(DEFAULT_LAYOUT);
}

const label = (name, unitOf) => `${niceName(name)} [${unitOf(name)}]`;

/** A select of one channel (a tile's). */
export function channelSelect({ id, names, value, unitOf, onChange, ariaLabel }) {
  const s = el(
    "select",
    { id, class: "tile-pick", "aria-label": ariaLabel },
    names.map((n) => el("option", { value: n, text: label(n, unitOf), selected: n === value })),
  );
  s.addEventListener("change", () => onChange(s.value));
  return s;
}

/** A drop-down list of checkboxes, one per channel (a strip chart's); at least one stays chosen. */
export function channelChecks({ id, names, chosen, unitOf, onChange }) {
  const box = el("div", { class: "chan-list", role: "group", "aria-label": "Channels of this chart" });
  const checks = names.map((n) => {
    const c = el("input", { type: "checkbox", value: n, checked: chosen.includes(n), name: `${id}-${n}` });
    box.append(el("label", { class: "chan-opt" }, c, ` ${label(n, unitOf)}`));
    return c;
  });
  box.addEventListener("change", (e) => {
    const picked = checks.filter((c) => c.checked).map((c) => c.value);
    if (!picked.length) {
      e.target.checked = true;
      return;
    }
    // the order chosen is kept: earlier picks first, the new one last
    onChange([...chosen.filter((n) => picked.includes(n)), ...picked.filter((n) => !chosen.includes(n))]);
  });
  return el("details", { class: "chan-picker", id }, el("summary", { text: "Channels" }), box);
}

/** The window selector: 10 s to 10 min. */
export function windowSelect(value, onChange) {
  const fmtW = (s) => (s < 60 ? `${s} s` : `${s / 60} min`);
  const s = el(
    "select",
    { id: "window-select", "aria-label": "Time window" },
    WINDOWS_S.map((w) => el("option", { value: w, text: fmtW(w), selected: w === value })),
  );
  s.addEventListener("change", () => onChange(Number(s.value)));
  return s;
}
