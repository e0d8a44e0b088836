// DOM helpers, form fields with units and live validation, error placement, formatting.

export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "class") node.className = v;
    else if (k === "text") node.textContent = v;
    else if (k === "html") node.innerHTML = v;
    else if (k.startsWith("on") && typeof v === "function") node.addEventListener(k.slice(2), v);
    else if (k === "dataset") Object.assign(node.dataset, v);
    else if (v === true) node.setAttribute(k, "");
    else node.setAttribute(k, v);
  }
  for (const c of children.flat()) {
    if (c === null || c === undefined || c === false) continue;
    node.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return node;
}

/** An identifier (``emergency_stop``) that may wrap after its underscores, never inside a word. */
export function breakable(text) {
  const span = el("span");
  String(text ?? "—")
    .split("_")
    .forEach((part, i, parts) => {
      span.append(i < parts.length - 1 ? `${part}_` : part);
      if (i < parts.length - 1) span.append(document.createElement("wbr"));
    });
  return span;
}

export const $ = (sel, root = document) => root.querySelector(sel);
export const $$ = (sel, root = document) => Array.from(root.querySelectorAll(sel));

export function fmt(v, digits = 1) {
  if (v === null || v === undefined || Number.isNaN(v)) return "—";
  if (typeof v !== "number") return String(v);
  if (Math.abs(v) < 1e-12) v = 0; // a set-point decayed to 4e-19 rpm is 0 rpm, not a number in exponent form
  if (Math.abs(v) >= 1e5 || (Math.abs(v) < 1e-3 && v !== 0)) return v.toExponential(3);
  return v.toFixed(digits);
}

/** `v` to `digits` significant digits in fixed notation (0.457, 12.3, 200, 1234); exponent form only below 1e-4. */
export function fmtSig(v, digits = 3) {
  if (v === null || v === undefined || Number.isNaN(v)) return "—";
  if (typeof v !== "number") return String(v);
  if (v === 0 || !Number.isFinite(v)) return String(v);
  const decimals = digits - 1 - Math.floor(Math.log10(Math.abs(v)));
  if (decimals > 6) return v.toExponential(digits - 1);
  return v.toFixed(Math.max(0, decimals));
}

/** An alarm's acknowledgement as the alarm lists show it: who, at what session time [s] (as the list's other times). */
export function ackText(a) {
  if (!a.acknowledged_by) return "—";
  const t = a.acknowledged_time_s;
  // a run stored before the session time was kept has only its "at" (a wall clock, or "t=… s" from a reset)
  return t === null || t === undefined
    ? `${a.acknowledged_by} ${a.acknowledged_at ?? ""}`.trim()
    : `${a.acknowledged_by} at ${fmt(t, 3)} s`;
}

/** The wall clock an alarm was acknowledged at, for the cell's title (none in a batch run). */
export function ackTitle(a) {
  if (a.acknowledged_time_s === null || a.acknowledged_time_s === undefined || !a.acknowledged_at) return undefined;
  return `acknowledged ${fmtDate(a.acknowledged_at)} (${a.acknowledged_at})`;
}

export function fmtDate(iso) {
  if (!iso) return "—";
  const d = new Date(iso.endsWith("Z") || iso.includes("+") ? iso : iso + "Z");
  return d.toLocaleString(undefined, {
    year: "numeric",
    month: "2-digit",
    day: "2-digit",
    hour: "2-digit",
    minute: "2-digit",
    second: "2-digit",
  });
}

export function statusBadge(status) {
  return el("span", { class: `badge st-${status}`, text: status });
}

/** A warning badge beside the status of a run that succeeded with warnings (run.has_warnings); its reason is the tooltip. */
export function warningBadge(run) {
  if (!run?.has_warnings) return null;
  return el("span", {
    class: "badge st-warnings",
    title: run.reason,
    text: "⚠ warnings",
    role: "note",
    "aria-label": run.reason,
  });
}

let toastTimer = null;
export function toast(message, kind = "info") {
  const box = $("#toast");
  if (!box) return;
  box.textContent = message;
  box.className = `toast show ${kind}`;
  clearTimeout(toastTimer);
  toastTimer = setTimeout(() => {
    box.className = "toast";
  }, 4000);
}

// ---- forms --------------------------------------------------------------------------
// A field spec: {path, label, unit, type: "number"|"select"|"text"|"int", min, max, minExclusive,
//                maxExclusive, step, value, options:[[value,label]], help, show: (values)=>bool}
let fieldSeq = 0;

export function field(spec) {
  const id = `f-${spec.path.replace(/[^a-z0-9]+/gi, "-")}-${++fieldSeq}`;
  let input;
  if (spec.type === "select") {
    input = el(
      "select",
      { id, name: spec.path },
      spec.options.map(([v, l]) => el("option", { value: v, text: l ?? v, selected: String(v) === String(spec.value) })),
    );
  } else if (spec.type === "checks") {
    input = el(
      "div",
      { id, class: "checks", role: "group", tabindex: -1 },
      spec.options.map(([v, l]) =>
        el(
          "label",
          { class: "chip" },
          el("input", { type: "checkbox", value: v, checked: (spec.value || []).includes(v) }),
          ` ${l ?? v}`,
        ),
      ),
    );
  } else if (spec.type === "pairs") {
    input = pairsWidget(id, spec);
  } else if (spec.type === "picker") {
    input = pickerWidget(id, spec);
  } else if (spec.type === "text") {
    input = el("input", {
      id,
      name: spec.path,
      type: "text",
      value: spec.value ?? "",
      maxlength: spec.maxLength,
      placeholder: spec.placeholder,
    });
  } else {
    input = el("input", {
      id,
      name: spec.path,
      type: "number",
      inputmode: "decimal",
      value: spec.value,
      step: spec.step ?? (spec.type === "int" ? 1 : "any"),
      min: spec.min,
      max: spec.max,
      placeholder: spec.placeholder,
    });
  }
  const label = el(
    spec.type === "checks" ? "span" : "label",
    { for: spec.type === "checks" ? undefined : id, class: "flabel" },
    spec.label,
    spec.unit ? el("span", { class: "unit", text: ` [${spec.unit}]` }) : null,
  );
  const err = el("div", { class: "field-error", role: "alert", "aria-live": "polite", id: id + "-err" });
  input.setAttribute("aria-describedby", id + "-err");
  if (spec.title) input.title = spec.title;
  const wrap = el(
    "div",
    { class: spec.wide ? "field wide" : "field", dataset: { field: spec.path } }, // wide: the whole row of its grid
    label,
    el("div", { class: "input-row" }, input, spec.unit ? el("span", { class: "unit-suffix", text: spec.unit }) : null),
    spec.help ? el("div", { class: "help", text: spec.help }) : null,
    err,
  );
  wrap._spec = spec;
  wrap._input = input;
  wrap._err = err;
  input.addEventListener("input", () => validateField(wrap));
  input.addEventListener("change", () => validateField(wrap));
  return wrap;
}

/** An editable (x, y) table: rows of two number inputs, add / remove rows. `spec.columns` = [{label, unit, min, max, step}, ...]. */
function pairsWidget(id, spec) {
  const body = el("tbody");
  const box = el("div", { id, class: "pairs", role: "group", tabindex: -1 });
  const head = el(
    "thead",
    {},
    el(
      "tr",
      {},
      spec.columns.map((c) => el("th", { text: `${c.label}${c.unit ? ` [${c.unit}]` : ""}` })),
      el("th", { text: "" }),
    ),
  );
  const addRow = (pair = ["", ""]) => {
    const cells = spec.columns.map((c, k) =>
      el("input", {
        type: "number",
        inputmode: "decimal",
        step: c.step ?? "any",
        min: c.min,
        max: c.max,
        value: pair[k],
        "aria-label": `${c.label} [${c.unit || ""}] row`,
      }),
    );
    const del = el("button", {
      type: "button",
      class: "icon-btn pair-del",
      title: "Remove row",
      "aria-label": "Remove row",
      text: "✕",
    });
    const tr = el(
      "tr",
      {},
      cells.map((c) => el("td", {}, c)),
      el("td", {}, del),
    );
    del.addEventListener("click", () => {
      tr.remove();
      box.dispatchEvent(new Event("input", { bubbles: true }));
    });
    body.append(tr);
    return tr;
  };
  const add = el("button", { type: "button", class: "btn small pair-add", text: "+ Add row" });
  add.addEventListener("click", () => {
    const tr = addRow();
    tr.querySelector("input").focus();
    box.dispatchEvent(new Event("input", { bubbles: true }));
  });
  for (const p of spec.value || []) addRow(p);
  box.append(
    el("table", { class: "tbl pairs-tbl" }, head, body),
    el("div", { class: "btn-row" }, add, spec.empty ? el("span", { class: "muted small", text: spec.empty }) : null),
  );
  box.rows = () => Array.from(body.querySelectorAll("tr")).map((tr) => Array.from(tr.querySelectorAll("input")));
  box.setRows = (pairs) => {
    body.replaceChildren();
    for (const p of pairs) addRow(p);
  };
  return box;
}

/**
 * A table of items to pick from, one checkbox a row (`spec.columns` = header labels).
 * `box.setItems(items, note)` fills it: items = [{value, cells: [Node|string], title}]; the value is
 * the checked values in list order.  `spec.empty` is shown while there are no items.
 */
function pickerWidget(id, spec) {
  const body = el("tbody");
  const note = el("div", { class: "muted small picker-note" });
  const box = el(
    "div",
    { id, class: "picker", role: "group", tabindex: -1 },
    el(
      "div",
      { class: "picker-wrap" },
      el(
        "table",
        { class: "tbl picker-tbl" },
        el(
          "thead",
          {},
          el(
            "tr",
            {},
            el("th", { class: "pick-col", text: "" }),
            spec.columns.map((c) => el("th", { text: c })),
          ),
        ),
        body,
      ),
    ),
    note,
  );
  box.setItems = (items, text = "") => {
    const keep = new Set(box.selected());
    body.replaceChildren(
      ...items.map((it) => {
        const cb = el("input", {
          type: "checkbox",
          value: it.value,
          checked: keep.has(it.value) && !it.disabled,
          disabled: !!it.disabled,
          "aria-label": `choose ${it.title || it.value}`,
        });
        const tr = el(
          "tr",
          { dataset: { value: it.value }, title: it.disabled || it.title, class: it.disabled ? "disabled" : undefined },
          el("td", { class: "pick-col" }, cb),
          it.cells.map((c) => el("td", {}, c)),
        );
        cb.addEventListener("change", () => tr.classList.toggle("picked", cb.checked));
        tr.addEventListener("click", (e) => {
          if (!cb.disabled && !e.target.closest("a, input")) cb.click();
        });
        tr.classList.toggle("picked", cb.checked);
        return tr;
      }),
    );
    if (!items.length && spec.empty)
      body.append(el("tr", {}, el("td", { colspan: spec.columns.length + 1, class: "muted", text: spec.empty })));
    note.textContent = text;
    box.dispatchEvent(new Event("change", { bubbles: true }));
  };
  box.selected = () => Array.from(body.querySelectorAll("input:checked")).map((c) => c.value);
  box.select = (values) => {
    for (const c of body.querySelectorAll("input[type=checkbox]")) {
      c.checked = values.includes(c.value);
      c.closest("tr").classList.toggle("picked", c.checked);
    }
    box.dispatchEvent(new Event("change", { bubbles: true }));
  };
  box.setItems([], "");
  return box;
}

function rangeText(s) {
  const u = s.unit ? ` ${s.unit}` : "";
  if (s.min !== undefined && s.max !== undefined) {
    const lo = s.minExclusive ? `above ${s.min}` : `${s.min}`;
    const hi = s.maxExclusive ? `below ${s.max}` : `${s.max}`;
    if (s.minExclusive || s.maxExclusive) return `must be ${lo} and ${s.maxExclusive ? hi : "at most " + hi}${u}`;
    return `must be between ${lo} and ${hi}${u}`;
  }
  if (s.min !== undefined) return `must be ${s.minExclusive ? "above" : "at least"} ${s.min}${u}`;
  if (s.max !== undefined) return `must be ${s.maxExclusive ? "below" : "at most"} ${s.max}${u}`;
  return "";
}

export function fieldValue(wrap) {
  const s = wrap._spec;
  const raw = wrap._input.value;
  if (s.type === "checks") return Array.from(wrap._input.querySelectorAll("input:checked")).map((c) => c.value);
  if (s.type === "picker") return wrap._input.selected();
  if (s.type === "pairs")
    return wrap._input.rows().map((r) => r.map((c) => (String(c.value).trim() === "" ? NaN : Number(c.value))));
  if (s.type === "select") return s.numeric ? Number(raw) : raw;
  if (s.optional && String(raw).trim() === "") return null;
  if (s.type === "text") return raw;
  return raw.trim() === "" ? NaN : Number(raw);
}

/** Client-side check of one field; shows/clears its message; returns the message or "". */
export function validateField(wrap) {
  const s = wrap._spec;
  let msg = "";
  if ((s.type === "number" || s.type === "int") && !(s.optional && fieldValue(wrap) === null)) {
    const v = fieldValue(wrap);
    const limits = typeof s.limits === "function" ? s.limits() : {};
    const spec = { ...s, ...limits };
    if (!Number.isFinite(v)) msg = "enter a number";
    else if (s.type === "int" && !Number.isInteger(v)) msg = "must be a whole number";
    else {
      const low = spec.min !== undefined && (spec.minExclusive ? v <= spec.min : v < spec.min);
      const high = spec.max !== undefined && (spec.maxExclusive ? v >= spec.max : v > spec.max);
      if (low || high) msg = `${v}${s.unit ? " " + s.unit : ""} is out of range: ${rangeText(spec)}`;
    }
  }
  if (s.type === "pairs") {
    wrap._input.querySelectorAll("input.cell-invalid").forEach((c) => c.classList.remove("cell-invalid"));
    const rows = wrap._input.rows();
    for (let r = 0; r < rows.length && !msg; r++) {
      for (let c = 0; c < 2 && !msg; c++) {
        const col = s.columns[c],
          raw = rows[r][c].value,
          v = Number(raw);
        if (String(raw).trim() === "" || !Number.isFinite(v)) msg = `row ${r + 1}: ${col.label} — enter a number`;
        else if ((col.min !== undefined && v < col.min) || (col.max !== undefined && v > col.max))
          msg =
            `row ${r + 1}: ${col.label} ${v} ${col.unit || ""} is out of range: must be between ${col.min} and ${col.max} ${col.unit || ""}`
              .replace(/ +/g, " ")
              .trim();
        if (msg) rows[r][c].classList.add("cell-invalid");
      }
    }
    if (!msg && s.minRows && rows.length < s.minRows) msg = `add at least ${s.minRows} row${s.minRows > 1 ? "s" : ""}`;
  }
  if (!msg && s.check) msg = s.check(fieldValue(wrap)) || "";
  setFieldError(wrap, msg);
  return msg;
}

export function setFieldError(wrap, msg) {
  wrap._err.textContent = msg || "";
  wrap.classList.toggle("invalid", !!msg);
  wrap._input.setAttribute("aria-invalid", msg ? "true" : "false");
}

/** A form built from field specs; returns {node, fields, values(), validate(), showApiError(err), clearErrors()}. */
export function buildForm(specs, { onChange } = {}) {
  const fields = specs.map((s) => field(s));
  const byPath = new Map(fields.map((f) => [f._spec.path, f]));
  const node = el("div", { class: "form-grid" }, fields);
  const formError = el("div", { class: "form-error", role: "alert" });
  const refresh = (notify = true) => {
    const vals = rawValues();
    for (const f of fields) {
      const show = f._spec.show ? f._spec.show(vals) : true;
      f.hidden = !show;
    }
    if (notify && onChange) onChange(vals);
  };
  const rawValues = () => {
    const out = {};
    for (const f of fields) out[f._spec.path] = fieldValue(f);
    return out;
  };
  for (const f of fields) f._input.addEventListener("input", () => refresh());
  for (const f of fields) f._input.addEventListener("change", () => refresh());
  const api = {
    node,
    fields,
    byPath,
    formError,
    refresh,
    values: rawValues,
    visible: () => fields.filter((f) => !f.hidden),
    validate() {
      formError.textContent = "";
      if (window.EB_SKIP_CLIENT_VALIDATION) return true; // test hook: lets a test exercise server-side 422s
      let bad = null;
      for (const f of api.visible()) {
        const m = validateField(f);
        if (m && !bad) bad = f;
      }
      if (bad) bad._input.focus();
      return !bad;
    },
    clearErrors() {
      formError.textContent = "";
      for (const f of fields) setFieldError(f, "");
    },
    /** Place a server error (ApiError) next to the field it names, in words. */
    showApiError(err, prefix = "") {
      let path = err.field || "";
      if (prefix && path.startsWith(prefix)) path = path.slice(prefix.length);
      let target = locate(path, err.message, byPath, api.visible());
      if (!target && err.message) {
        // generic fallback: an error whose field is not on this form (or absent) may still name one in its message
        const named = api
          .visible()
          .map((f) => f._spec.path)
          .filter((p) => err.message.includes(p))
          .sort((a, b) => b.length - a.length);
        if (named.length) target = byPath.get(named[0]);
      }
      const text = humanize(err);
      if (target && target._spec.type === "pairs") {
        const rest = path
          .slice(target._spec.path.length + 1)
          .split(".")
          .map(Number);
        const row = target._input.rows()[rest[0]];
        target._input.querySelectorAll("input.cell-invalid").forEach((c) => c.classList.remove("cell-invalid"));
        if (row && Number.isInteger(rest[0])) {
          const cell = row[Number.isInteger(rest[1]) ? rest[1] : 0];
          cell.classList.add("cell-invalid");
          const col = Number.isInteger(rest[1]) ? target._spec.columns[rest[1]] : null;
          setFieldError(target, `row ${rest[0] + 1}${col ? `, ${col.label}${col.unit ? ` [${col.unit}]` : ""}` : ""}: ${text}`);
          cell.focus();
          formError.textContent = "";
          return target;
        }
      }
      if (target && target._spec.type === "picker") {
        // "model_ids.<k>": the k-th chosen item is marked, and named in the message
        const k = Number(path.slice(target._spec.path.length + 1));
        const rows = Array.from(target._input.querySelectorAll("tbody tr")).filter((tr) => tr.querySelector("input:checked"));
        target._input.querySelectorAll("tr.row-invalid").forEach((tr) => tr.classList.remove("row-invalid"));
        const row = Number.isInteger(k) && path.length > target._spec.path.length ? rows[k] : null;
        if (row) {
          row.classList.add("row-invalid");
          row.scrollIntoView({ block: "nearest" });
        }
        const name = row ? row.querySelector("td:nth-child(2)")?.textContent : "";
        setFieldError(target, row ? `chosen model ${k + 1}${name ? ` (${name})` : ""}: ${text}` : text);
        target._input.focus();
        formError.textContent = "";
        return target;
      }
      if (target) {
        setFieldError(target, text);
        target._input.focus();
        formError.textContent = "";
      } else {
        formError.textContent = (err.field && !err.field.startsWith("<") ? `${err.field}: ` : "") + text;
      }
      return target;
    },
  };
  refresh(false);
  return api;
}

function locate(path, message, byPath, visible) {
  if (!path) return null;
  if (byPath.has(path)) return byPath.get(path);
  // a model-level error ("throttle") naming a sub-field in its message, e.g. "end_s must be ..."
  const children = visible.filter((f) => f._spec.path.startsWith(path + "."));
  for (const f of children) {
    const leaf = f._spec.path.slice(path.length + 1);
    if (message && message.includes(leaf)) return f;
  }
  if (byPath.has(path + ".type")) return byPath.get(path + ".type");
  if (children.length) return children[0];
  const parts = path.split(".");
  while (parts.length > 1) {
    parts.pop();
    const p = parts.join(".");
    if (byPath.has(p)) return byPath.get(p);
    if (byPath.has(p + ".type")) return byPath.get(p + ".type");
  }
  return null;
}

export function humanize(err) {
  let m = String(err.message || "invalid value").replace(/^Value error, /, "");
  if (err.status === 0) return m;
  if (m && m[0] === m[0].toLowerCase()) m = m[0].toUpperCase() + m.slice(1);
  return m;
}

/** Turn flat {"a.b": v} into nested {a:{b:v}}. */
export function nest(flat) {
  const out = {};
  for (const [path, v] of Object.entries(flat)) {
    const parts = path.split(".");
    let node = out;
    for (let i = 0; i < parts.length - 1; i++) node = node[parts[i]] ??= {};
    node[parts[parts.length - 1]] = v;
  }
  return out;
}

export function debounce(fn, ms) {
  let t = null;
  return (...args) => {
    clearTimeout(t);
    t = setTimeout(() => fn(...args), ms);
  };
}

export function progressBar() {
  const bar = el("div", { class: "progress-fill" });
  const label = el("span", { class: "progress-label", text: "0 %" });
  const node = el(
    "div",
    { class: "progress", role: "progressbar", "aria-valuemin": 0, "aria-valuemax": 100, "aria-valuenow": 0 },
    bar,
    label,
  );
  return {
    node,
    set(frac, text) {
      const p = Math.max(0, Math.min(1, frac || 0)) * 100;
      bar.style.width = p.toFixed(1) + "%";
      node.setAttribute("aria-valuenow", p.toFixed(0));
      label.textContent = text || `${p.toFixed(0)} %`;
    },
  };
}

export function table(headers, rows, { cls = "" } = {}) {
  return el(
    "table",
    { class: `tbl ${cls}` },
    el(
      "thead",
      {},
      el(
        "tr",
        {},
        headers.map((h) => el("th", { text: h })),
      ),
    ),
    el(
      "tbody",
      {},
      rows.map((r) =>
        el(
          "tr",
          {},
          r.map((c) => el("td", {}, c)),
        ),
      ),
    ),
  );
}
