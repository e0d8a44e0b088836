// The console's keyboard shortcuts (S start, X stop, L charts live, [ ] { } throttle steps) and
// their help; Esc is the app shell's on every page (the emergency stop).
import { el } from "../ui.js";

export function keyHelp() {
  return el(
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
  );
}

const THROTTLE_STEP_DEG = { "]": 1, "[": -1, "}": 5, "{": -5 };

/** Binds the shortcuts on the document: `start`, `stop`, `follow` (charts live), `nudgeThrottle(deg)`; returns the unbind. */
export function bindKeys(store, { start, stop, follow, nudgeThrottle }) {
  function onKey(e) {
    if (e.key === "Escape") return; // the app shell's session bar owns Esc on every page
    const t = e.target;
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    if (t && ((t.tagName === "INPUT" && t.type !== "range") || t.tagName === "SELECT" || t.tagName === "TEXTAREA")) return;
    const k = (e.key || "").toLowerCase();
    if (k === "s" || k === "x" || k === "l") {
      e.preventDefault();
      ({ s: start, x: stop, l: follow })[k]();
    } else if (store.st.running && THROTTLE_STEP_DEG[e.key]) nudgeThrottle(THROTTLE_STEP_DEG[e.key]);
  }
  document.addEventListener("keydown", onKey);
  return () => document.removeEventListener("keydown", onKey);
}
