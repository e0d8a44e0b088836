// Bench: the live console (session, e-stop, dyno, throttle, strip charts) and the batch bench-run form.
// The live console's parts are modules of web/js/console/, one concept each, sharing the session
// through one store (console/state.js); renderLive only composes them.
import { api } from "./api.js";
import { el, fmt, buildForm, humanize } from "./ui.js";
import { batchSpecs, batchConfig } from "./forms.js";
import { withSchema } from "./schema.js";
import { createStore } from "./console/state.js";
import { startForm } from "./console/start.js";
import { sessionLife } from "./console/lifecycle.js";
import { controlsPanel } from "./console/controls.js";
import { alarmsPanel } from "./console/alarms.js";
import { limitsPanel } from "./console/limits.js";
import { sequencePanel } from "./console/sequence.js";
import { displayPanel } from "./console/display.js";
import { reattach } from "./console/lease.js";
import { keyHelp, bindKeys } from "./console/keys.js";

export async function renderBench(root, { tab }) {
  const tabs = el(
    "div",
    { class: "tabs", role: "tablist" },
    el("a", {
      href: "#/bench/live",
      role: "tab",
      class: tab === "live" ? "active" : "",
      "aria-selected": String(tab === "live"),
      text: "Live console",
    }),
    el("a", {
      href: "#/bench/batch",
      role: "tab",
      class: tab === "batch" ? "active" : "",
      "aria-selected": String(tab === "batch"),
      text: "Batch run",
    }),
  );
  root.append(el("div", { class: "page-head" }, el("h1", { text: "Bench" }), tabs));
  return tab === "batch" ? renderBatch(root) : renderLive(root);
}

// ---------------------------------------------------------------------------------------
/** The live console: its panels, built on one store, laid out as two columns (controls, display). */
function renderLive(root) {
  const store = createStore();
  const form = startForm(store);
  const display = displayPanel(store);
  const life = sessionLife(store, { form, names: display.names });
  const alarms = alarmsPanel(store);
  const sequence = sequencePanel(store);
  const controls = controlsPanel(store);
  const limits = limitsPanel(store);
  store.refreshButtons();

  const statePanel = el(
    "div",
    {},
    alarms.stateLine,
    alarms.safeBox,
    sequence.box,
    el("div", { class: "btn-row" }, alarms.ackBtn, sequence.pauseBtn),
  );
  const controlPanel = el(
    "section",
    { class: "panel controls", "aria-label": "Bench controls" },
    life.estop,
    el("h2", { text: "Session" }),
    form.node,
    el("div", { class: "btn-row" }, life.startBtn, life.stopBtn),
    form.startMode,
    store.sessionMsg,
    store.sessionInfo,
    statePanel,
    el("h2", { text: "Dynamometer" }),
    ...controls.dyno,
    el("h2", { text: "Engine" }),
    ...controls.engine,
    el("h2", { text: "Throttle" }),
    ...controls.throttle,
    keyHelp(),
  );
  const chartPanel = el(
    "section",
    { class: "panel charts-panel", "aria-label": "Live charts" },
    display.head,
    alarms.panel,
    limits.node,
    display.chartGrid,
  );
  root.append(el("div", { class: "bench-layout" }, controlPanel, chartPanel));
  root.append(controls.dialog);
  const unbindKeys = bindKeys(store, {
    start: life.start,
    stop: life.stop,
    follow: display.follow,
    nudgeThrottle: controls.nudgeThrottle,
  });

  // the charts first, then the session this tab held (its backfill needs the display's channels)
  display.init().then(() => reattach(store, life));

  return () => {
    unbindKeys();
    life.dispose();
    display.dispose();
    alarms.dispose();
  };
}

// ---------------------------------------------------------------------------------------
async function renderBatch(root) {
  const form = buildForm(await withSchema("bench", batchSpecs()));
  const runBtn = el("button", {
    class: "btn primary",
    id: "batch-run",
    type: "submit",
    text: "Run bench test",
    title: "Submit (Ctrl+Enter)",
  });
  const msg = el("div", { class: "form-error", id: "batch-msg", role: "alert" });
  const recent = el("div", { id: "batch-recent" });
  const formEl = el(
    "form",
    { class: "panel batch-form", novalidate: true, id: "batch-form" },
    el("h2", { text: "Batch bench run" }),
    el("p", {
      class: "muted",
      text: "Simulates the bench at full speed (1 kHz) with the chosen throttle signal and dyno mode. Opens the run view with progress and cancel.",
    }),
    form.node,
    form.formError,
    msg,
    el("div", { class: "btn-row" }, runBtn, el("span", { class: "muted", text: "Ctrl+Enter submits" })),
  );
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
      if (err.field) form.showApiError(err);
      else msg.textContent = humanize(err);
    } finally {
      runBtn.disabled = false;
    }
  });
  formEl.addEventListener("keydown", (e) => {
    if (e.key === "Enter" && (e.ctrlKey || e.metaKey)) {
      e.preventDefault();
      formEl.requestSubmit();
    }
  });
  root.append(
    el(
      "div",
      { class: "batch-layout" },
      formEl,
      el("section", { class: "panel" }, el("h2", { text: "Recent bench runs" }), recent),
    ),
  );
  api
    .listRuns({ kind: "bench", limit: 8, sort: "-created_at" })
    .then((list) => {
      if (!list.items.length) {
        recent.append(el("p", { class: "muted", text: "No bench runs yet." }));
        return;
      }
      recent.append(
        el(
          "ul",
          { class: "run-list" },
          list.items.map((r) =>
            el(
              "li",
              {},
              el("a", { href: `#/runs/${r.id}`, text: r.label || r.id.slice(0, 8) }),
              " ",
              el("span", { class: `badge st-${r.status}`, text: r.status }),
              el("span", { class: "muted", text: ` ${fmt(r.sim_duration_s, 1)} s` }),
            ),
          ),
        ),
      );
    })
    .catch((e) => recent.append(el("p", { class: "form-error", text: humanize(e) })));
  return null;
}
