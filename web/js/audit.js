// Admin page: the audit log with filters, paging and CSV export; deleted runs and datasets to restore; retention.
import { api } from "./api.js";
import { el, fmtDate, humanize, table, toast } from "./ui.js";

const PAGE = 50;

export async function renderAudit(root, query) {
  const filters = {};
  for (const k of ["actor", "action", "target", "after", "before"]) filters[k] = query.get(k) || "";
  let offset = Number(query.get("offset") || 0);

  const inputs = {};
  const form = el("form", { class: "panel audit-filters", id: "audit-filters" }, el("h2", { text: "Audit log" }));
  const row = el("div", { class: "filter-row" });
  for (const [k, label, type, hint] of [
    ["actor", "Who", "text", "user name"],
    ["action", "What", "text", "e.g. run. or auth.login"],
    ["target", "Target", "text", "run id, user, token"],
    ["after", "From (UTC)", "datetime-local", ""],
    ["before", "To (UTC)", "datetime-local", ""],
  ]) {
    const input = el("input", { id: `audit-${k}`, name: k, type, placeholder: hint, value: filters[k] });
    inputs[k] = input;
    row.append(el("label", { class: "filter" }, el("span", { text: label }), input));
  }
  const apply = el("button", { class: "btn primary", type: "submit", id: "audit-apply", text: "Filter" });
  const csv = el("a", { class: "btn", id: "audit-csv", text: "Export CSV", download: "enginebench-audit.csv" });
  const msg = el("div", { class: "form-error", role: "alert" });
  form.append(row, el("div", { class: "btn-row" }, apply, csv), msg);
  const results = el("div", { id: "audit-results" });
  const pager = el("div", { class: "btn-row pager" });
  const deletedPanel = el("section", { class: "panel", id: "deleted-runs" });
  const deletedDatasetsPanel = el("section", { class: "panel", id: "deleted-datasets" });
  root.append(form, el("section", { class: "panel" }, results, pager), deletedPanel, deletedDatasetsPanel);

  const current = () => Object.fromEntries(Object.entries(inputs).map(([k, i]) => [k, i.value.trim()]));

  async function load() {
    const f = current();
    csv.href = api.auditCsvUrl(f);
    msg.textContent = "";
    let page;
    try {
      page = await api.audit({ ...f, limit: PAGE, offset });
    } catch (e) {
      msg.textContent = humanize(e);
      return;
    }
    const rows = page.items.map((e) => [
      fmtDate(e.at),
      e.actor,
      e.role,
      e.via,
      e.source,
      e.action,
      e.target,
      Object.keys(e.detail || {}).length ? JSON.stringify(e.detail) : "",
    ]);
    results.replaceChildren(
      el("p", { class: "muted", id: "audit-total", text: `${page.total} entr${page.total === 1 ? "y" : "ies"}` }),
      table(["When", "Who", "Role", "Via", "From", "What", "Target", "Detail"], rows, { cls: "audit-table" }),
    );
    const prev = el("button", { class: "btn small", text: "← Newer", disabled: offset === 0 });
    const next = el("button", { class: "btn small", text: "Older →", disabled: offset + PAGE >= page.total });
    prev.addEventListener("click", () => {
      offset = Math.max(0, offset - PAGE);
      load();
    });
    next.addEventListener("click", () => {
      offset += PAGE;
      load();
    });
    pager.replaceChildren(prev, next);
  }

  async function loadDeleted() {
    let deleted, retention;
    try {
      [deleted, retention] = await Promise.all([api.deletedRuns(), api.retention()]);
    } catch (e) {
      deletedPanel.replaceChildren(el("div", { class: "form-error", text: humanize(e) }));
      return;
    }
    const days = el("input", {
      id: "retention-days",
      type: "number",
      min: 0,
      max: 3650,
      step: 1,
      value: retention.retention_days,
    });
    const save = el("button", { class: "btn small", id: "retention-save", text: "Save" });
    save.addEventListener("click", async () => {
      try {
        await api.setRetention(Number(days.value));
        toast(`Deleted runs are kept ${days.value} day(s)`, "ok");
        load();
      } catch (e) {
        toast(humanize(e), "bad");
      }
    });
    const rows = deleted.map((r) => {
      const restore = el("button", { class: "btn small", text: "Restore", "data-run": r.id });
      restore.addEventListener("click", async () => {
        try {
          await api.restoreRun(r.id);
          toast(`Run ${r.id.slice(0, 8)} restored`, "ok");
          loadDeleted();
          load();
        } catch (e) {
          toast(humanize(e), "bad");
        }
      });
      return [
        r.label || r.id.slice(0, 8),
        r.kind,
        r.created_by,
        `${fmtDate(r.deleted_at)} by ${r.deleted_by || "?"}`,
        fmtDate(r.purge_at),
        restore,
      ];
    });
    deletedPanel.replaceChildren(
      el("h2", { text: "Deleted runs" }),
      el(
        "div",
        { class: "filter-row" },
        el("label", { class: "filter" }, el("span", { text: "Keep deleted runs and datasets for [days]" }), days),
        save,
      ),
      rows.length
        ? table(["Run", "Kind", "Owner", "Deleted", "Purged after", ""], rows, { cls: "deleted-table" })
        : el("p", { class: "muted", text: "No deleted runs." }),
    );
  }

  async function loadDeletedDatasets() {
    let deleted;
    try {
      deleted = await api.deletedDatasets();
    } catch (e) {
      deletedDatasetsPanel.replaceChildren(el("div", { class: "form-error", text: humanize(e) }));
      return;
    }
    const rows = deleted.map((d) => {
      const restore = el("button", { class: "btn small", text: "Restore", "data-dataset": d.id });
      restore.addEventListener("click", async () => {
        try {
          await api.restoreDataset(d.id);
          toast(`Dataset ${d.name || d.id.slice(0, 8)} restored`, "ok");
          loadDeletedDatasets();
          load();
        } catch (e) {
          toast(humanize(e), "bad");
        }
      });
      return [
        d.name || d.id.slice(0, 8),
        d.created_by,
        `${fmtDate(d.deleted_at)} by ${d.deleted_by || "?"}`,
        fmtDate(d.purge_at),
        restore,
      ];
    });
    deletedDatasetsPanel.replaceChildren(
      el("h2", { text: "Deleted datasets" }),
      rows.length
        ? table(["Dataset", "Owner", "Deleted", "Purged after", ""], rows, { cls: "deleted-datasets-table" })
        : el("p", { class: "muted", text: "No deleted datasets." }),
    );
  }

  form.addEventListener("submit", (ev) => {
    ev.preventDefault();
    offset = 0;
    load();
  });
  await Promise.all([load(), loadDeleted(), loadDeletedDatasets()]);
}
