// A live sequence's place in the console: where it is (step, phase, stationary points, skipped
// steps), Skip (ends the present step now, no stationary point; the next follows) and Pause/Resume
// (holds the demand; a session without a sequence refuses it).
import { el, fmt } from "../ui.js";

const PHASE = { start: "starting", settle: "settling", dwell: "dwell" };

function progress(q) {
  return q.state === "running"
    ? `step ${q.step}/${q.n_steps}${q.label ? ` “${q.label}”` : ""} (${PHASE[q.phase]})`
    : `${q.state}`;
}

/** Returns `box` (the sequence's progress and Skip) and `pauseBtn`. */
export function sequencePanel(store) {
  const { st } = store;
  const line = el("div", { class: "session-info", id: "seq-progress" });
  const skipBtn = el("button", {
    class: "btn small",
    id: "live-skip",
    disabled: true,
    title: "End the present sequence step now and go on with the next",
    text: "Skip step",
  });
  const box = el("div", { class: "seq-box", id: "seq-box", hidden: true }, line, el("div", { class: "btn-row" }, skipBtn));
  const pauseBtn = el("button", { class: "btn small", id: "live-pause", disabled: true, text: "Pause" });
  store.subscribe("state", (ls) => {
    const q = ls.sequence;
    pauseBtn.textContent = ls.state === "paused" ? "Resume" : "Pause";
    box.hidden = !q;
    if (!q) return;
    const skipped = q.skipped || [];
    line.replaceChildren(
      "Sequence: ",
      el("strong", { text: progress(q) }),
      ` · ${q.n_points} stationary point${q.n_points === 1 ? "" : "s"} recorded`,
      ...(skipped.length
        ? [
            el("br"),
            el("span", {
              id: "seq-skipped",
              text: `Skipped: ${skipped.map((k) => `step ${k.step}${k.label ? ` “${k.label}”` : ""} at ${fmt(k.time_s, 1)} s by ${k.by}`).join("; ")}`,
            }),
          ]
        : []),
    );
  });
  store.subscribe("buttons", () => {
    const operating = st.running && !st.tripped;
    const q = st.live && st.live.sequence;
    pauseBtn.disabled = !operating || !q; // pause holds a live sequence; a session without one refuses it (409)
    skipBtn.disabled = !(st.running && !st.stopping && st.live && st.live.state === "running" && q && q.state === "running");
  });
  skipBtn.addEventListener("click", () => {
    skipBtn.disabled = true;
    store.action("skip");
  });
  pauseBtn.addEventListener("click", () => store.action(st.live && st.live.state === "paused" ? "resume" : "pause"));
  return { box, pauseBtn };
}
