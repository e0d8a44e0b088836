// App shell: hash router, header nav, status bar, server connection indicator.
import { api } from "./api.js";
import { $, $$, el } from "./ui.js";
import { purge } from "./charts.js";
import { renderBench } from "./bench.js";
import { renderHistory, renderCompare } from "./history.js";
import { renderRun } from "./run.js";
import { renderKind } from "./kinds.js";
import { initSessionBar } from "./session.js";
import { renderSequences } from "./sequences.js";
import { renderDatasets } from "./datasets.js";
import { renderSweep } from "./sweep.js";
import { session, loadUser, renderLogin } from "./auth.js";
import { renderAudit } from "./audit.js";
import { renderAccount } from "./account.js";
import { renderUsers } from "./users.js";

const routes = [
  [
    /^\/?$/,
    () => {
      location.replace("#/bench");
      return null;
    },
  ],
  [/^\/bench(?:\/(live|batch))?$/, (m, q) => renderBench(main(), { tab: m[1] || q.get("tab") || "live" }), "bench"],
  [/^\/history$/, (m, q) => renderHistory(main(), q), "history"],
  [/^\/compare$/, (m, q) => renderCompare(main(), q), "history"],
  [/^\/runs\/([0-9a-zA-Z_-]+)$/, (m) => renderRun(main(), m[1]), "history"],
  [/^\/sequences$/, () => renderSequences(main()), "sequences"],
  [/^\/datasets$/, () => renderDatasets(main()), "datasets"],
  [/^\/(identify|validate|cruise|paper)$/, (m, q) => renderKind(main(), m[1], q), null],
  [/^\/sweep(?:\/([0-9a-zA-Z_-]+))?$/, (m, q) => renderSweep(main(), m[1], q), "sweep"],
  [/^\/login$/, (m, q) => renderLogin(main(), q), "login"],
  [/^\/audit$/, (m, q) => renderAudit(main(), q), "audit"],
  [/^\/account$/, () => renderAccount(main()), "account"],
  [/^\/users$/, () => renderUsers(main()), "users"],
];

const main = () => $("#main");
let cleanup = null;

/** Status bar fields set by pages: {run, status, mode, rtf, time, frames, dropped}. */
export function setStatus(fields) {
  for (const [k, v] of Object.entries(fields)) {
    const node = $(`#sb-${k}`);
    if (node) node.textContent = v === undefined || v === null || v === "" ? "—" : String(v);
  }
}
export function resetStatus() {
  setStatus({ run: null, status: null, mode: null, rtf: null, time: null, frames: null, dropped: null });
}

async function route() {
  const hash = location.hash.replace(/^#/, "") || "/";
  const [path, qs] = hash.split("?");
  const query = new URLSearchParams(qs || "");
  if (session.required && !session.user && path !== "/login") {
    // log in first, then come back
    location.replace(`#/login?next=${encodeURIComponent("#" + hash)}`);
    return;
  }
  if (cleanup) {
    try {
      cleanup();
    } catch (e) {
      console.warn(e);
    }
    cleanup = null;
  }
  purge(main());
  resetStatus();
  document.getElementById("banner").hidden = true;
  for (const [re, fn, nav] of routes) {
    const m = path.match(re);
    if (!m) continue;
    const name = nav === null ? m[1] : nav;
    $$("nav a").forEach((a) => a.classList.toggle("active", a.dataset.route === name));
    main().replaceChildren();
    try {
      cleanup = (await fn(m, query)) || null;
    } catch (e) {
      console.warn(e);
      main().replaceChildren(
        el(
          "div",
          { class: "panel error-panel" },
          el("h2", { text: "This page could not be shown" }),
          el("p", { text: e.message }),
        ),
      );
    }
    return;
  }
  $$("nav a").forEach((a) => a.classList.remove("active"));
  main().replaceChildren(
    el(
      "div",
      { class: "panel" },
      el("h2", { text: "Page not found" }),
      el("p", {}, "No page at ", el("code", { text: hash }), ". ", el("a", { href: "#/bench", text: "Go to the bench" })),
    ),
  );
}

async function pollHealth() {
  const conn = $("#sb-conn");
  try {
    const h = await api.health();
    conn.className = "sb-item ok";
    conn.querySelector(".sb-v").textContent = `server ok · ${h.active_jobs} job(s) · ${h.live_sessions} live session(s)`;
  } catch {
    conn.className = "sb-item bad";
    conn.querySelector(".sb-v").textContent = "server unreachable";
  }
}

window.addEventListener("hashchange", route);
window.addEventListener("enginebench:unauthenticated", () => {
  // the session ended (expired, logged out elsewhere)
  if (!location.hash.startsWith("#/login")) {
    session.user = null;
    session.required = true;
    route();
  }
});
window.addEventListener("DOMContentLoaded", async () => {
  try {
    await loadUser();
  } catch {
    /* shown by the health indicator */
  }
  try {
    const meta = await api.meta();
    // the code version begins with the release ("0.1.0+55ad479-dirty"): shown once, so the header keeps to one line
    const version = $("#server-version");
    version.textContent = `v${meta.code_version}`;
    version.title = `EngineBench ${meta.version}, code ${meta.code_version}`;
  } catch {
    /* shown by the health indicator */
  }
  pollHealth();
  setInterval(pollHealth, 5000);
  initSessionBar();
  route();
});
