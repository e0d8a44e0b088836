// Run view: status, progress + cancel while running (stream), summary, events, plots, annotation, export, rerun, delete.
// A running live session gets Stop / Emergency stop / Open in console instead of Cancel and Rerun; an ended one's Rerun replays it.
import { api, openStream } from "./api.js";
import {
  el,
  fmt,
  fmtDate,
  statusBadge,
  warningBadge,
  progressBar,
  table,
  humanize,
  toast,
  ackText,
  ackTitle,
  breakable,
} from "./ui.js";
import { plotChannels, loadPlotly, niceName, units, StripChart } from "./charts.js";
import { setStatus } from "./app.js";
import { STUDY_KINDS, renderStudy } from "./studies.js";

const ACTIVE = ["queued", "running"];
/** Run kinds whose signals stream while they run (server/routes/stream.py STREAMED_KINDS). */
const STREAMED_KINDS = ["bench", "live"];
export const RUN_PLOTS = [
  ["plot-speed", "Shaft speed", "speed [rpm]", ["speed_rpm", "speed_setpoint_rpm", "speed_measured_rpm"]],
  ["plot-torque", "Torques", "torque [Nm]", ["engine_torque_nm", "dyno_torque_nm", "load_torque_nm"]],
  ["plot-throttle", "Throttle", "throttle [deg]", ["throttle_command_deg", "throttle_deg"]],
  ["plot-dyno", "Dyno current and voltage", "current [A]", ["dyno_current_a", "dyno_voltage_v"], "voltage [V]"],
  ["plot-pressure", "Pressures", "pressure [kPa]", ["manifold_pressure_kpa", "boost_pressure_kpa", "exhaust_pressure_kpa"]],
  ["plot-air", "Air flows", "air flow [g/s]", ["throttle_air_flow_gps", "cylinder_air_flow_gps"]],
];

export async function renderRun(root, id) {
  const stats = (window.runView = { id, loaded: false, status: null, plotted: false });
  let stream = null,
    flushTimer = null,
    pollTimer = null,
    disposed = false;
  const head = el("div", { class: "page-head" });
  const body = el("div", { class: "run-body" });
  root.append(head, body);

  let run;
  try {
    run = await api.getRun(id);
  } catch (e) {
    head.append(el("h1", { text: "Run not found" }));
    body.append(
      el("div", { class: "panel" }, el("p", { text: humanize(e) }), el("a", { href: "#/history", text: "Back to history" })),
    );
    return null;
  }
  const u = await units();

  const statusEl = el("span", { id: "run-status" });
  const prog = progressBar();
  prog.node.id = "run-progress";
  const cancelBtn = el("button", { class: "btn danger", id: "run-cancel", text: "Cancel run" });
  const rerunBtn = el("button", { class: "btn", id: "run-rerun", text: "Rerun" });
  const deleteBtn = el("button", {
    class: "btn",
    id: "run-delete",
    text: "Delete",
    title: "Delete this run, its signals and its models",
  });
  const stopBtn = el("button", {
    class: "btn",
    id: "run-stop",
    text: "Stop session",
    title: "End the session normally (not while another client holds its control lease)",
  });
  const estopBtn = el("button", {
    class: "btn danger",
    id: "run-estop",
    text: "Emergency stop",
    title: "Throttle closed, fuel cut, session ended",
  });
  const consoleLink = el("a", {
    class: "btn",
    id: "run-console",
    href: "#/bench",
    text: "Open in console",
    title: "The Bench console lists running sessions to take control of",
  });
  const isLive = run.kind === "live";
  const csv = el("a", { class: "btn", id: "export-csv", href: api.exportUrl(id, "csv"), download: "", text: "Export CSV" });
  const pq = el("a", {
    class: "btn",
    id: "export-parquet",
    href: api.exportUrl(id, "parquet"),
    download: "",
    text: "Export Parquet",
  });
  const reason = el("div", { class: "reason", id: "run-reason" });
  const msg = el("div", { class: "form-error", role: "alert" });
  head.append(
    el(
      "div",
      {},
      el("div", { class: "crumbs" }, el("a", { href: "#/history", text: "History" }), " / run"),
      el(
        "h1",
        {},
        el("span", { id: "run-title", text: run.label || `${run.kind} run` }),
        " ",
        el("code", { class: "run-id", text: id.slice(0, 8) }),
        " ",
        statusEl,
      ),
    ),
    el("div", { class: "btn-row" }, cancelBtn, stopBtn, estopBtn, consoleLink, rerunBtn, csv, pq, deleteBtn),
  );

  const summaryBox = el("div", { id: "run-summary" });
  const eventsBox = el("div", { id: "run-events" });
  const liveBox = el("div", { id: "run-live" });
  const modelsBox = el("div", { id: "run-models" });
  const labelIn = el("input", { type: "text", id: "run-label", value: run.label, maxlength: 200, "aria-label": "Label" });
  const notesIn = el("textarea", { id: "run-notes", rows: 3, maxlength: 20000, "aria-label": "Notes" }, run.notes || "");
  const saveBtn = el("button", { class: "btn small", id: "run-save", text: "Save" });
  const annot = el(
    "div",
    { class: "annot" },
    el("label", { for: "run-label", text: "Label" }),
    labelIn,
    el("label", { for: "run-notes", text: "Notes" }),
    notesIn,
    el("div", { class: "btn-row" }, saveBtn),
    msg,
  );
  const plots = el("div", { class: "plot-grid" });
  const live = el("div", { class: "plot-grid", id: "run-live", hidden: true });
  body.append(
    el(
      "div",
      { class: "run-top" },
      el(
        "section",
        { class: "panel" },
        el("h2", { text: "Status" }),
        prog.node,
        reason,
        el("div", { class: "meta-grid", id: "run-meta" }),
        el("h2", { text: "Annotation" }),
        annot,
      ),
      el(
        "section",
        { class: "panel" },
        el("h2", { text: "Summary" }),
        summaryBox,
        liveBox,
        el("h2", { text: "Events" }),
        eventsBox,
        modelsBox,
      ),
    ),
    el("section", { class: "panel" }, el("h2", { text: "Signals" }), live, plots),
    el(
      "details",
      { class: "panel" },
      el("summary", { text: "Run configuration (JSON)" }),
      el("pre", { class: "json", id: "run-config", text: JSON.stringify(run.config, null, 2) }),
    ),
  );

  saveBtn.addEventListener("click", async () => {
    msg.textContent = "";
    try {
      const r = await api.updateRun(id, { label: labelIn.value, notes: notesIn.value });
      document.getElementById("run-title").textContent = r.label || `${r.kind} run`;
      toast("Saved", "ok");
    } catch (e) {
      msg.textContent = humanize(e);
    }
  });
  cancelBtn.addEventListener("click", async () => {
    cancelBtn.disabled = true;
    try {
      await api.cancelRun(id);
      toast("Cancelling…");
    } catch (e) {
      msg.textContent = humanize(e);
      cancelBtn.disabled = false;
    }
  });
  stopBtn.addEventListener("click", async () => {
    msg.textContent = "";
    try {
      await api.stop(id, null);
      toast("Stopping…");
    } catch (e) {
      msg.textContent = humanize(e);
    }
  });
  estopBtn.addEventListener("click", async () => {
    try {
      await api.estop(id, null);
      toast("Emergency stop sent", "bad");
    } catch (e) {
      msg.textContent = humanize(e);
    }
  });
  deleteBtn.addEventListener("click", async () => {
    if (
      !window.confirm(
        `Delete run ${id.slice(0, 8)} (${run.label || run.kind}) with its signals and models? This cannot be undone.`,
      )
    )
      return;
    try {
      await api.deleteRun(id);
      toast("Run deleted", "ok");
      location.hash = "#/history";
    } catch (e) {
      msg.textContent = humanize(e);
    }
  });
  rerunBtn.addEventListener("click", async () => {
    try {
      const c = await api.rerun(id);
      location.hash = `#/runs/${c.id}`;
    } catch (e) {
      msg.textContent = humanize(e);
    }
  });

  function paint(r) {
    run = r;
    stats.status = r.status;
    statusEl.replaceChildren(statusBadge(r.status), warningBadge(r) || "");
    const active = ACTIVE.includes(r.status);
    cancelBtn.hidden = !active || isLive;
    cancelBtn.disabled = false;
    stopBtn.hidden = estopBtn.hidden = consoleLink.hidden = !(active && isLive);
    // an ended live run is rerun as a replay of its action log (same seed, bit for bit), never as a new session
    rerunBtn.hidden = isLive && active;
    rerunBtn.title = isLive
      ? "Replay the operator's logged actions as a batch run (same seed: the same samples)"
      : "Run again with the same config and seed";
    deleteBtn.hidden = active;
    csv.hidden = pq.hidden = active || !r.n_samples;
    prog.set(
      active ? r.progress : r.status === "succeeded" ? 1 : r.progress,
      active
        ? `${(100 * (r.progress || 0)).toFixed(0)} % ${r.progress_message || ""}`
        : `${r.status} · ${fmt(r.sim_duration_s, 2)} s simulated`,
    );
    reason.textContent = r.reason || "";
    reason.className = `reason ${r.status === "failed" || r.status === "tripped" ? "bad" : r.has_warnings ? "warn" : ""}`;
    document.getElementById("run-meta").replaceChildren(
      ...[
        ["Kind", r.kind],
        ["Created", fmtDate(r.created_at)],
        ["Started", fmtDate(r.started_at)],
        ["Finished", fmtDate(r.finished_at)],
        ["Wall time", r.wall_duration_s == null ? "—" : `${fmt(r.wall_duration_s, 2)} s`],
        // while a run is active its stored totals are not written yet; the progress bar shows how far it is
        ["Simulated", active ? "in progress" : `${fmt(r.sim_duration_s, 2)} s`],
        ["Samples", active ? "in progress" : r.n_samples],
        ["Seed", r.seed],
        ["Code", r.code_version],
        ["Rerun of", r.rerun_of ? el("a", { href: `#/runs/${r.rerun_of}`, text: r.rerun_of.slice(0, 8) }) : "—"],
        ...(r.sweep_id ? [["Sweep", el("a", { href: `#/runs/${r.sweep_id}`, text: r.sweep_id.slice(0, 8) })]] : []),
      ].flatMap(([k, v]) => [el("span", { class: "k", text: k }), el("span", { class: "v" }, v)]),
    );
    // a live run's alarm list, transitions and action log are tables of their own (below)
    const {
      alarms,
      transitions,
      action_log: _log,
      end_state: _end,
      stationary_points: points,
      skipped_steps: skipped,
      sequence_state: _seq,
      ...plain
    } = r.summary || {};
    const sum = Object.entries(plain);
    const study = STUDY_KINDS.includes(r.kind);
    summaryBox.replaceChildren(
      sum.length && study
        ? table(
            ["Quantity", "Value", "Unit"],
            studyHeadline(r).map(([k, v, u]) => [k, v, u]),
            { cls: "summary" },
          )
        : sum.length
          ? table(
              ["Quantity", "Value", "Unit"],
              flatten(plain).map(([k, v]) => [
                k.replace(/_(rpm|nm|s|deg|a|v|kpa|hz|pct)$/i, "").replace(/[_.]/g, " "),
                v === null
                  ? "—"
                  : typeof v === "number"
                    ? Number.isInteger(v)
                      ? String(v)
                      : fmt(v, 2)
                    : typeof v === "string"
                      ? v
                      : JSON.stringify(v),
                unitOf(k),
              ]),
              { cls: "summary" },
            )
          : el("p", { class: "muted", text: active ? "The summary appears when the run finishes." : "No summary." }),
    );
    const pointCols = [
      ["speed_rpm", "rpm", 1],
      ["engine_torque_nm", "Nm", 2],
      ["dyno_torque_nm", "Nm", 2],
      ["throttle_deg", "deg", 2],
      ["manifold_pressure_kpa", "kPa", 1],
      ["dyno_current_a", "A", 1],
    ];
    liveBox.replaceChildren(
      ...(points
        ? [
            el("h2", { text: "Stationary points (mean ± std over each step's record window)" }),
            el(
              "div",
              { class: "btn-row" },
              el("a", { class: "btn small", id: "points-csv", href: api.pointsUrl(id, "csv"), download: "", text: "Points CSV" }),
              el("a", {
                class: "btn small",
                id: "points-parquet",
                href: api.pointsUrl(id, "parquet"),
                download: "",
                text: "Points Parquet",
              }),
            ),
            el(
              "div",
              { class: "scroll", id: "run-points" },
              table(
                [
                  "Step",
                  "Label",
                  "Window [s]",
                  ...pointCols.map(([c, u]) => `${c.replace(/_(rpm|nm|deg|kpa|a)$/, "").replace(/_/g, " ")} [${u}]`),
                ],
                points.map((p) => [
                  p.step,
                  p.label,
                  `${fmt(p.t0_s, 3)}–${fmt(p.t1_s, 3)}`,
                  ...pointCols.map(
                    ([c, , d]) => `${fmt(p.mean[c], d)} ± ${fmt(Math.abs(p.std[c]) < 1e-9 ? 0 : p.std[c], d + 1)}`,
                  ),
                ]),
                { cls: "alarm-tbl wrap-cells" },
              ),
            ),
          ]
        : []),
      ...(skipped && skipped.length
        ? [
            el("h2", { text: "Skipped steps" }),
            el(
              "div",
              { class: "scroll", id: "run-skipped" },
              table(
                ["Step", "Label", "Skipped at [s]", "By"],
                skipped.map((k) => [k.step, k.label || "—", fmt(k.time_s, 3), k.by]),
                { cls: "alarm-tbl" },
              ),
            ),
          ]
        : []),
      ...(alarms
        ? [
            el("h2", { text: "Alarms" }),
            alarms.length
              ? el(
                  "div",
                  { class: "scroll", id: "run-alarms" },
                  table(
                    ["Time [s]", "Limit", "Channel", "Level", "Value", "Limit value", "Reaction", "Cleared [s]", "Acknowledged"],
                    alarms.map((a) => [
                      fmt(a.time_s, 3),
                      breakable(a.limit),
                      breakable(a.channel),
                      breakable(a.level),
                      `${fmt(a.value, 1)} ${a.unit}`,
                      a.limit_value === null ? `— (by ${a.by})` : `${a.limit_value} ${a.unit}`,
                      breakable(a.reaction),
                      a.cleared_time_s === null ? "—" : fmt(a.cleared_time_s, 3),
                      el("span", { text: ackText(a), title: ackTitle(a) }),
                    ]),
                    { cls: "alarm-tbl wrap-cells" },
                  ),
                )
              : el("p", { class: "muted", text: "No alarms." }),
            el("h2", { text: "State transitions" }),
            el(
              "div",
              { class: "scroll", id: "run-transitions" },
              table(
                ["Time [s]", "From", "To", "By", "Reason"],
                (transitions || []).map((t) => [fmt(t.time_s, 3), t.from_state, t.to_state, t.by, t.reason]),
                { cls: "alarm-tbl wrap-last" },
              ),
            ),
          ]
        : []),
    );
    const evs = (r.events || []).filter((e) => e.kind !== "command" || (r.events || []).length < 200);
    eventsBox.replaceChildren(
      evs.length
        ? el(
            "div",
            { class: "scroll" },
            table(
              ["Time [s]", "Event", "Message"],
              evs.map((e) => [fmt(e.time_s, 3), el("span", { class: `ev ev-${e.kind}`, text: e.kind }), e.message || ""]),
            ),
          )
        : el("p", { class: "muted", text: "No events." }),
    );
    modelsBox.replaceChildren(
      ...(r.models && r.models.length
        ? [
            el("h2", { text: "Models" }),
            table(
              ["Name", "Created", "Id"],
              r.models.map((m) => [
                m.name,
                fmtDate(m.created_at),
                el("code", {
                  title: m.id,
                  text: m.id.length > 12 ? `${m.id.slice(0, 8)}…${m.id.slice(m.id.lastIndexOf("-"))}` : m.id.slice(0, 8),
                }),
              ]),
            ),
          ]
        : []),
    );
    setStatus({ run: id.slice(0, 8), status: r.status });
  }

  async function plotStored() {
    await loadPlotly();
    const chans = [...new Set(RUN_PLOTS.flatMap((p) => p[3]))];
    const sig = await api.signals(id, { channels: chans, maxPoints: 2000 });
    plots.replaceChildren();
    for (const [pid, title, yTitle, names, y2Title] of RUN_PLOTS) {
      const box = el("div", { class: "chart", id: pid });
      plots.append(box);
      await plotChannels(box, {
        title,
        yTitle,
        y2Title,
        series: names
          .filter((n) => sig.channels[n])
          .map((n) => ({
            name: `${niceName(n)} [${sig.units[n] || u[n]}]`,
            x: sig.t,
            y: sig.channels[n],
            unit: sig.units[n] || u[n],
            y2: !!y2Title && n === "dyno_voltage_v",
          })),
      });
    }
    stats.plotted = true;
    stats.points = sig.t.length;
  }

  paint(run);
  stats.loaded = true;
  if (STUDY_KINDS.includes(run.kind)) {
    // study runs: progress by polling, then the same result panels as the kind pages
    const sigPanel = plots.closest("section");
    sigPanel.querySelector("h2").textContent = "Results";
    const results = el("div", { id: "run-results" });
    plots.replaceWith(results);
    live.remove();
    const poll = async () => {
      if (disposed) return;
      let r;
      try {
        r = await api.getRun(id);
      } catch (e) {
        msg.textContent = humanize(e);
        return;
      }
      if (ACTIVE.includes(r.status)) {
        paint(r);
        pollTimer = setTimeout(poll, 500);
        return;
      }
      paint(r);
      await renderStudy(results, r);
      stats.plotted = true;
    };
    if (ACTIVE.includes(run.status)) {
      results.append(el("p", { class: "muted", text: "The results appear when the run finishes." }));
      pollTimer = setTimeout(poll, 500);
    } else {
      await renderStudy(results, run);
      stats.plotted = true;
    }
    return () => {
      disposed = true;
      clearTimeout(pollTimer);
    };
  }
  if (ACTIVE.includes(run.status) && !STREAMED_KINDS.includes(run.kind)) {
    // a sequence, replay or sweep streams no signals (the server refuses channels for it): its progress, polled
    const poll = async () => {
      if (disposed) return;
      const r = await api.getRun(id);
      paint(r);
      if (ACTIVE.includes(r.status)) pollTimer = setTimeout(poll, 500);
      else if (r.n_samples) await plotStored();
    };
    pollTimer = setTimeout(poll, 500);
  } else if (ACTIVE.includes(run.status)) {
    // stream: progress + a live preview of speed and torque
    live.hidden = false;
    const charts = [
      new StripChart(el("div", { class: "chart", id: "live-speed" }), {
        title: "Shaft speed (live)",
        yTitle: "speed [rpm]",
        channels: [
          { name: "speed_rpm", unit: "rpm" },
          { name: "speed_setpoint_rpm", unit: "rpm", dash: "dot" },
        ],
        windowS: 600,
      }),
      new StripChart(el("div", { class: "chart", id: "live-torque" }), {
        title: "Torques (live)",
        yTitle: "torque [Nm]",
        channels: [
          { name: "engine_torque_nm", unit: "Nm" },
          { name: "dyno_torque_nm", unit: "Nm" },
        ],
        windowS: 600,
      }),
    ];
    charts.forEach((c) => live.append(c.container));
    await loadPlotly();
    await Promise.all(charts.map((c) => c.init()));
    flushTimer = setInterval(() => charts.forEach((c) => c.flush()), 100);
    let frames = 0;
    const finish = async () => {
      if (disposed) return;
      clearInterval(flushTimer);
      clearInterval(pollTimer);
      const r = await api.getRun(id);
      if (ACTIVE.includes(r.status)) {
        setTimeout(finish, 300);
        return;
      }
      paint(r);
      live.hidden = true;
      if (r.n_samples) await plotStored();
    };
    stream = openStream(id, {
      channels: ["speed_rpm", "speed_setpoint_rpm", "engine_torque_nm", "dyno_torque_nm"],
      onFrame: (f) => {
        frames++;
        charts.forEach((c) => c.push(f.t, f.channels));
        prog.set(
          f.progress,
          `${(100 * (f.progress || 0)).toFixed(0)} % · ${f.t.length ? fmt(f.t[f.t.length - 1], 1) + " s simulated" : ""}`,
        );
        statusEl.replaceChildren(statusBadge(f.status));
        setStatus({
          status: f.status,
          frames,
          dropped: f.dropped,
          time: f.t.length ? fmt(f.t[f.t.length - 1], 2) + " s" : undefined,
        });
      },
      onEnd: finish,
      onClose: (info) => {
        if (!info.byClient && !info.ended) finish();
      },
    });
    // a run that finished before the socket opened ends without frames; poll as a safety net
    pollTimer = setInterval(async () => {
      try {
        const r = await api.getRun(id);
        if (!ACTIVE.includes(r.status)) finish();
        else prog.set(r.progress);
      } catch {
        /* keep streaming */
      }
    }, 2000);
  } else if (run.n_samples) {
    await plotStored();
  } else {
    plots.append(el("p", { class: "muted", text: "This run has no stored signals." }));
  }
  return () => {
    disposed = true;
    if (stream) stream.close();
    clearInterval(flushTimer);
    clearInterval(pollTimer);
  };
}

/** The few headline numbers of a study run's summary (the full results are rendered below). */
function studyHeadline(r) {
  const s = r.summary || {};
  const out = [];
  if (r.kind === "identification") {
    out.push(
      ["Excitation amplitude", fmt(s.amplitude_deg, 3), "deg"],
      ["Reconstruction RMS (filtered)", fmt(s.reconstruction?.filtered_rms_nm, 3), "Nm"],
    );
    for (const [m, e] of Object.entries(s.methods || {}))
      out.push([`${m.toUpperCase()} fit, held-out chirp`, fmt(e.fit_percent_chirp, 2), "%"]);
    out.push(["Elapsed", fmt(s.elapsed_s, 2), "s"]);
  } else if (r.kind === "validation") {
    for (const [q, per] of Object.entries(s.rmse || {}))
      for (const [m, e] of Object.entries(per))
        out.push([
          `RMSE ${q} ${m.toUpperCase()}`,
          fmt(e.rmse_nm, 4) + (e.diverged ? " (diverged)" : e.oscillating ? " (oscillating)" : ""),
          "Nm",
        ]);
  } else if (r.kind === "cruise") {
    for (const [c, e] of Object.entries(s.metrics || {}))
      out.push([`${c}: max deviation / RMSE`, `${fmt(e.max_deviation_rpm, 2)} / ${fmt(e.rmse_rpm, 2)}`, "rpm"]);
  } else if (r.kind === "paper") {
    out.push(["Elapsed", fmt(s.elapsed_s, 2), "s"]);
    for (const [m, e] of Object.entries(s.identification || {}))
      out.push([`${m.toUpperCase()} fit, held-out chirp`, fmt(e.fit_percent, 2), "%"]);
  }
  return out;
}

function unitOf(key) {
  const m = key.match(/_(rpm|nm|s|deg|a|v|kpa|hz|pct)$/i);
  if (!m) return key.startsWith("n_") ? "" : "";
  return { rpm: "rpm", nm: "Nm", s: "s", deg: "deg", a: "A", v: "V", kpa: "kPa", hz: "Hz", pct: "%" }[m[1].toLowerCase()];
}

/** Nested summaries (e.g. fit % per method) as dotted rows, one level of lists kept as JSON. */
function flatten(obj, prefix = "") {
  const out = [];
  for (const [k, v] of Object.entries(obj || {})) {
    const key = prefix ? `${prefix}.${k}` : k;
    if (v && typeof v === "object" && !Array.isArray(v)) out.push(...flatten(v, key));
    else out.push([key, v]);
  }
  return out;
}
