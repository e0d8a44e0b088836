// History: shared run list (filter, search, label editing, select → compare), and the compare view.
import { api } from "./api.js";
import { el, fmt, fmtDate, statusBadge, warningBadge, debounce, humanize, toast } from "./ui.js";
import { plotChannels, loadPlotly, niceName, COLORS } from "./charts.js";

const PAGE = 25;

export async function renderHistory(root, query) {
  const meta = await api.meta();
  const state = {
    kind: query.get("kind") || "",
    status: query.get("status") || "",
    q: query.get("q") || "",
    sort: query.get("sort") || "-created_at",
    offset: Number(query.get("offset") || 0),
  };
  const selected = new Set();
  window.historyView = { loaded: false, total: 0 };

  const kindSel = el(
    "select",
    { id: "filter-kind", "aria-label": "Kind" },
    el("option", { value: "", text: "All kinds" }),
    [...new Set([...meta.run_kinds, "identification", "validation", "cruise", "paper"])].map((k) =>
      el("option", { value: k, text: k, selected: k === state.kind }),
    ),
  );
  const statusSel = el(
    "select",
    { id: "filter-status", "aria-label": "Status" },
    el("option", { value: "", text: "All statuses" }),
    meta.run_statuses.map((s) => el("option", { value: s, text: s, selected: s === state.status })),
  );
  const search = el("input", {
    type: "search",
    id: "filter-q",
    placeholder: "Search label or notes",
    value: state.q,
    "aria-label": "Search label or notes",
  });
  const sortSel = el(
    "select",
    { id: "sort", "aria-label": "Sort" },
    [
      ["-created_at", "Newest first"],
      ["created_at", "Oldest first"],
      ["-duration", "Longest simulated"],
      ["duration", "Shortest simulated"],
      ["-wall_duration", "Longest wall time"],
    ].map(([v, l]) => el("option", { value: v, text: l, selected: v === state.sort })),
  );
  const compareBtn = el("button", { class: "btn primary", id: "compare-btn", disabled: true, text: "Compare selected (0)" });
  const tbody = el("tbody", { id: "history-rows" });
  const pager = el("div", { class: "pager" });
  const msg = el("div", { class: "form-error", role: "alert" });

  root.append(
    el("div", { class: "page-head" }, el("h1", { text: "Run history" }), el("div", { class: "btn-row" }, compareBtn)),
    el(
      "section",
      { class: "panel" },
      el(
        "div",
        { class: "filters" },
        el("label", {}, "Kind ", kindSel),
        el("label", {}, "Status ", statusSel),
        el("label", { class: "grow" }, "Search ", search),
        el("label", {}, "Sort ", sortSel),
        el("span", { class: "muted", text: "Select 2–4 runs to overlay them." }),
      ),
      msg,
      el(
        "table",
        { class: "tbl history" },
        el(
          "thead",
          {},
          el(
            "tr",
            {},
            ["", "Label", "Kind", "Status", "Created", "Simulated [s]", "Wall [s]", "Samples", "Actions"].map((h) =>
              el("th", { text: h }),
            ),
          ),
        ),
        tbody,
      ),
      pager,
    ),
  );

  const syncHash = () => {
    const qs = new URLSearchParams();
    for (const [k, v] of Object.entries(state)) if (v && !(k === "sort" && v === "-created_at")) qs.set(k, v);
    const h = "#/history" + (qs.toString() ? "?" + qs : "");
    if (location.hash !== h) history.replaceState(null, "", h);
  };
  const updateCompare = () => {
    compareBtn.textContent = `Compare selected (${selected.size})`;
    compareBtn.disabled = selected.size < 2 || selected.size > 4;
    compareBtn.title = selected.size > 4 ? "Select at most 4 runs" : "";
  };

  function labelCell(r) {
    const text = el("span", { class: "label-text", text: r.label || "—" });
    const link = el("a", { href: `#/runs/${r.id}`, class: "run-link" }, text);
    const edit = el("button", {
      class: "icon-btn edit-label",
      title: "Edit label",
      "aria-label": `Edit label of run ${r.id.slice(0, 8)}`,
      text: "✎",
    });
    const cell = el("div", { class: "label-cell" }, link, edit, el("code", { class: "muted small", text: r.id.slice(0, 8) }));
    edit.addEventListener("click", () => {
      const input = el("input", {
        type: "text",
        value: r.label,
        maxlength: 200,
        class: "label-input",
        "aria-label": "New label",
      });
      const err = el("div", { class: "field-error" });
      cell.replaceChildren(input, err);
      input.focus();
      input.select();
      const save = async () => {
        try {
          const upd = await api.updateRun(r.id, { label: input.value });
          r.label = upd.label;
          cell.replaceWith(labelCell(r));
          toast("Label saved", "ok");
        } catch (e) {
          err.textContent = humanize(e);
        }
      };
      input.addEventListener("keydown", (e) => {
        if (e.key === "Enter") save();
        if (e.key === "Escape") {
          e.stopPropagation();
          cell.replaceWith(labelCell(r));
        }
      });
      input.addEventListener("blur", () => {
        if (input.isConnected && input.value !== r.label) save();
        else if (input.isConnected) cell.replaceWith(labelCell(r));
      });
    });
    return cell;
  }

  let latest = 0;
  /** Fetch and show the page; only the newest request renders, and a refresh (`quiet`) never replaces an open label edit. */
  async function load({ quiet = false } = {}) {
    const mine = ++latest;
    syncHash();
    if (!quiet) msg.textContent = "";
    let list;
    try {
      list = await api.listRuns({
        kind: state.kind,
        status: state.status,
        q: state.q,
        sort: state.sort,
        limit: PAGE,
        offset: state.offset,
      });
    } catch (e) {
      if (mine === latest) msg.textContent = humanize(e);
      return;
    }
    if (mine !== latest || (quiet && tbody.querySelector(".label-input"))) return;
    tbody.replaceChildren();
    if (!list.items.length) tbody.append(el("tr", {}, el("td", { colspan: 9, class: "muted empty", text: "No runs match." })));
    for (const r of list.items) {
      const cb = el("input", {
        type: "checkbox",
        class: "sel",
        "aria-label": `Select run ${r.label || r.id.slice(0, 8)}`,
        checked: selected.has(r.id),
        dataset: { id: r.id },
      });
      cb.addEventListener("change", () => {
        cb.checked ? selected.add(r.id) : selected.delete(r.id);
        updateCompare();
      });
      const done = !["queued", "running"].includes(r.status) && r.n_samples > 0;
      const rerun = el("button", { class: "btn small", text: "Rerun", title: "Run again with the same config and seed" });
      rerun.addEventListener("click", async () => {
        try {
          const c = await api.rerun(r.id);
          location.hash = `#/runs/${c.id}`;
        } catch (e) {
          msg.textContent = humanize(e);
        }
      });
      tbody.append(
        el(
          "tr",
          { dataset: { id: r.id } },
          el("td", {}, cb),
          el("td", {}, labelCell(r)),
          el("td", { text: r.kind }),
          el("td", { class: "status" }, statusBadge(r.status), warningBadge(r)),
          el("td", { text: fmtDate(r.created_at) }),
          el("td", { class: "num", text: fmt(r.sim_duration_s, 2) }),
          el("td", { class: "num", text: r.wall_duration_s == null ? "—" : fmt(r.wall_duration_s, 2) }),
          el("td", { class: "num", text: r.n_samples }),
          el(
            "td",
            { class: "actions" },
            el("a", { class: "btn small", href: `#/runs/${r.id}`, text: "Open" }),
            rerun,
            done ? el("a", { class: "btn small", href: api.exportUrl(r.id, "csv"), download: "", text: "CSV" }) : null,
            done ? el("a", { class: "btn small", href: api.exportUrl(r.id, "parquet"), download: "", text: "Parquet" }) : null,
          ),
        ),
      );
    }
    const prev = el("button", { class: "btn small", disabled: state.offset === 0, text: "◀ Previous" });
    const next = el("button", { class: "btn small", disabled: !list.has_more, text: "Next ▶" });
    prev.addEventListener("click", () => {
      state.offset = Math.max(0, state.offset - PAGE);
      load();
    });
    next.addEventListener("click", () => {
      state.offset += PAGE;
      load();
    });
    // the server counts up to a cap; past it the total is a lower bound
    const of = list.total_capped ? `more than ${list.total}` : `${list.total}`;
    pager.replaceChildren(
      prev,
      el("span", {
        class: "muted",
        text: list.items.length ? `${state.offset + 1}–${state.offset + list.items.length} of ${of}` : "0 runs",
      }),
      next,
    );
    window.historyView = { loaded: true, total: list.total, rows: list.items.length };
  }

  kindSel.addEventListener("change", () => {
    state.kind = kindSel.value;
    state.offset = 0;
    load();
  });
  statusSel.addEventListener("change", () => {
    state.status = statusSel.value;
    state.offset = 0;
    load();
  });
  sortSel.addEventListener("change", () => {
    state.sort = sortSel.value;
    load();
  });
  search.addEventListener(
    "input",
    debounce(() => {
      state.q = search.value.trim();
      state.offset = 0;
      load();
    }, 250),
  );
  compareBtn.addEventListener("click", () => {
    location.hash = `#/compare?ids=${[...selected].join(",")}`;
  });
  await load();
  const timer = setInterval(() => {
    if (tbody.querySelector(".st-running,.st-queued")) load({ quiet: true });
  }, 3000);
  return () => clearInterval(timer);
}

// ---------------------------------------------------------------------------------------
const DEFAULT_COMPARE = ["speed_rpm", "engine_torque_nm", "throttle_deg"];
const HIDDEN = new Set(["time_s", "flags", "dyno_mode"]);

/** y of (t, y) at the times `at`, linear, NaN outside (the difference trace's common time base). */
function interpAt(t, y, at) {
  const out = new Array(at.length).fill(NaN);
  let j = 0;
  for (let k = 0; k < at.length; k++) {
    const x = at[k];
    if (!(x >= t[0] && x <= t[t.length - 1])) continue;
    while (j < t.length - 2 && t[j + 1] < x) j++;
    const dt = t[j + 1] - t[j];
    out[k] = dt > 0 ? y[j] + ((y[j + 1] - y[j]) * (x - t[j])) / dt : y[j];
  }
  return out;
}

/** Compare 2-4 runs of any kind: channels are the union of the runs' own, charts share x zoom and cursor. */
export async function renderCompare(root, query) {
  const ids = (query.get("ids") || "").split(",").filter(Boolean).slice(0, 4);
  window.compareView = { loaded: false };
  root.append(
    el(
      "div",
      { class: "page-head" },
      el(
        "div",
        {},
        el("div", { class: "crumbs" }, el("a", { href: "#/history", text: "History" }), " / compare"),
        el("h1", { text: `Compare ${ids.length} runs` }),
      ),
    ),
  );
  if (ids.length < 2) {
    root.append(
      el(
        "div",
        { class: "panel" },
        el("p", { text: "Select 2–4 runs in the history to compare them." }),
        el("a", { href: "#/history", text: "Go to history" }),
      ),
    );
    return null;
  }
  const runs = await Promise.all(ids.map((id) => api.getRun(id).catch((e) => ({ id, error: humanize(e) }))));
  // each run's own channels and units (any kind: a cruise run's channels are not the bench's)
  const heads = await Promise.all(runs.map((r) => (r.error ? null : api.signals(r.id, { maxPoints: 10 }).catch(() => null))));
  const unitOf = {};
  const haveBy = runs.map((_, i) => new Set(heads[i] ? Object.keys(heads[i].channels) : []));
  for (const h of heads) if (h) Object.assign(unitOf, h.units);
  const all = [...new Set(haveBy.flatMap((h) => [...h]))].filter((c) => !HIDDEN.has(c));
  const common = all.filter((c) => haveBy.every((h, i) => runs[i].error || h.has(c)));
  const asked = (query.get("ch") || "").split(",").filter((c) => all.includes(c));
  const chosen = asked.length
    ? asked
    : DEFAULT_COMPARE.filter((c) => common.includes(c)).length
      ? DEFAULT_COMPARE.filter((c) => common.includes(c))
      : common.slice(0, 3);

  const picker = el(
    "div",
    { class: "channel-picker", id: "channel-picker", role: "group", "aria-label": "Channels" },
    all.map((c) => {
      const cb = el("input", { type: "checkbox", value: c, checked: chosen.includes(c), id: `ch-${c}` });
      const n = haveBy.filter((h) => h.has(c)).length;
      return el(
        "label",
        { class: "chip", for: `ch-${c}`, title: n < runs.length ? `in ${n} of ${runs.length} runs` : "" },
        cb,
        ` ${niceName(c)} [${unitOf[c] || "-"}]${n < runs.length ? ` (${n}/${runs.length})` : ""}`,
      );
    }),
  );
  const diffBox = el("input", { type: "checkbox", id: "compare-diff", checked: query.get("diff") === "1" });
  const options = el(
    "label",
    { class: "chip", for: "compare-diff", title: "each run minus the first, on the right axis" },
    diffBox,
    " difference to the first run",
  );
  const legend = el(
    "div",
    { class: "compare-legend" },
    runs.map((r, i) =>
      el(
        "span",
        { class: "chip" },
        el("span", { class: "swatch", style: `background:${COLORS[i]}` }),
        " ",
        el("a", {
          href: `#/runs/${r.id}`,
          text: r.error
            ? `${r.id.slice(0, 8)} (${r.error})`
            : `${r.label || r.kind} · ${r.kind} · ${r.id.slice(0, 8)} · ${r.status}`,
        }),
      ),
    ),
  );
  const note = el("p", { class: "muted", id: "compare-note" });
  const plots = el("div", { class: "plot-grid", id: "compare-plots" });
  root.append(
    el("section", { class: "panel" }, el("h2", { text: "Runs" }), legend, el("h2", { text: "Channels" }), picker, options, note),
    el("section", { class: "panel" }, plots),
  );
  if (!all.length)
    note.textContent = "None of these runs has stored signals to compare (a run that failed before simulating has none).";

  const cache = new Map();
  const name = (i) => `${runs[i].label || runs[i].kind || ""} ${runs[i].id.slice(0, 8)}`.trim();
  let syncing = false;
  function linkCharts(boxes) {
    for (const box of boxes) {
      box.on("plotly_relayout", (ev) => {
        // one x zoom for every chart
        if (syncing) return;
        const x = ev["xaxis.range"] || (ev["xaxis.range[0]"] !== undefined ? [ev["xaxis.range[0]"], ev["xaxis.range[1]"]] : null);
        const range = x ? { "xaxis.range": x } : ev["xaxis.autorange"] ? { "xaxis.autorange": true } : null;
        if (!range) return;
        syncing = true;
        Promise.all(boxes.filter((b) => b !== box).map((b) => window.Plotly.relayout(b, range))).finally(() => {
          syncing = false;
        });
      });
      box.on("plotly_hover", (ev) => {
        // one cursor: the same time on every chart
        if (syncing || !ev.points?.length) return;
        const x = ev.points[0].x;
        for (const b of boxes) if (b !== box) window.Plotly.Fx.hover(b, { xval: x }, ["xy"]);
      });
      box.on("plotly_unhover", () => {
        for (const b of boxes) if (b !== box) window.Plotly.Fx.unhover(b);
      });
    }
  }

  async function draw() {
    const chans = [...picker.querySelectorAll("input:checked")].map((c) => c.value);
    const diff = diffBox.checked;
    history.replaceState(null, "", `#/compare?ids=${ids.join(",")}&ch=${chans.join(",")}${diff ? "&diff=1" : ""}`);
    await loadPlotly();
    const need = chans.filter((c) => !cache.has(c));
    if (need.length) {
      const results = await Promise.all(
        runs.map((r, i) =>
          r.error || !need.some((c) => haveBy[i].has(c))
            ? null
            : api.signals(r.id, { channels: need.filter((c) => haveBy[i].has(c)), maxPoints: 2000 }).catch(() => null),
        ),
      );
      for (const c of need)
        cache.set(
          c,
          results.map((s) => (s && s.channels[c] ? { t: s.t, y: s.channels[c] } : { t: [], y: [] })),
        );
    }
    plots.replaceChildren();
    const boxes = [];
    const missing = [];
    for (const c of chans) {
      const box = el("div", { class: "chart", id: `cmp-${c}` });
      plots.append(box);
      boxes.push(box);
      const data = cache.get(c);
      data.forEach((s, i) => {
        if (!s.t.length && !runs[i].error) missing.push(`${name(i)} has no ${niceName(c)}`);
      });
      const series = data.map((s, i) => ({ name: name(i), x: s.t, y: s.y, unit: unitOf[c], color: COLORS[i] }));
      if (diff && data[0].t.length) {
        for (let i = 1; i < data.length; i++) {
          if (!data[i].t.length) continue;
          const other = interpAt(data[i].t, data[i].y, data[0].t);
          series.push({
            name: `${name(i)} − ${name(0)}`,
            x: data[0].t,
            y: other.map((v, k) => v - data[0].y[k]),
            unit: unitOf[c],
            color: COLORS[i],
            dash: "dot",
            y2: true,
          });
        }
      }
      await plotChannels(box, {
        title: `${niceName(c)} — overlay`,
        yTitle: `${niceName(c)} [${unitOf[c] || "-"}]`,
        y2Title: diff ? `difference [${unitOf[c] || "-"}]` : undefined,
        series,
      });
    }
    linkCharts(boxes);
    note.textContent = !all.length ? note.textContent : missing.length ? `${missing.join("; ")}.` : "";
    if (!chans.length) plots.append(el("p", { class: "muted", text: "Pick at least one channel." }));
    window.compareView = { loaded: true, channels: chans, runs: ids.length, diff };
  }
  picker.addEventListener("change", draw);
  diffBox.addEventListener("change", draw);
  await draw();
  return null;
}
