// The one module that talks to the EngineBench server (REST + WebSocket).
// Every failed request rejects with an ApiError carrying the server's
// {"error": {status, code, message, field}} body, so forms can place it next to a field.

export class ApiError extends Error {
  constructor({ status = 0, code = "network", message = "request failed", field = null } = {}) {
    super(message);
    this.status = status;
    this.code = code;
    this.field = field;
  }
}

async function request(method, path, { body, form, headers = {}, query } = {}) {
  let url = path;
  if (query) {
    const qs = new URLSearchParams();
    for (const [k, v] of Object.entries(query)) {
      if (v !== undefined && v !== null && v !== "") qs.set(k, String(v));
    }
    const s = qs.toString();
    if (s) url += "?" + s;
  }
  const init = { method, headers: { Accept: "application/json", ...headers } };
  if (method !== "GET" && method !== "HEAD") {
    const csrf = csrfToken(); // the session's CSRF token (double-submitted: cookie readable by this page only)
    if (csrf) init.headers["X-CSRF-Token"] = csrf;
  }
  if (body !== undefined) {
    init.headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(body);
  } else if (form !== undefined) init.body = form; // multipart/form-data: the browser sets the boundary
  let resp;
  try {
    resp = await fetch(url, init);
  } catch (e) {
    throw new ApiError({ message: `cannot reach the server (${e.message})` });
  }
  const text = await resp.text();
  let data = null;
  if (text) {
    try {
      data = JSON.parse(text);
    } catch {
      data = { raw: text };
    }
  }
  if (!resp.ok) {
    const err = (data && data.error) || {};
    if (resp.status === 401 && !path.startsWith("/api/auth/")) {
      window.dispatchEvent(new CustomEvent("enginebench:unauthenticated", { detail: err.message }));
    }
    throw new ApiError({
      status: resp.status,
      code: err.code || "http_" + resp.status,
      message: err.message || `${resp.status} ${resp.statusText}`,
      field: err.field ?? null,
    });
  }
  return data;
}

function csrfToken() {
  const m = document.cookie.match(/(?:^|;\s*)eb_csrf=([^;]+)/);
  return m ? decodeURIComponent(m[1]) : null;
}

/** Query string of the non-empty filters (for links such as the audit CSV). */
export function queryString(query) {
  const qs = new URLSearchParams();
  for (const [k, v] of Object.entries(query || {})) if (v !== undefined && v !== null && v !== "") qs.set(k, String(v));
  const s = qs.toString();
  return s ? "?" + s : "";
}

let metaPromise = null;
export const api = {
  meta() {
    return (metaPromise ??= request("GET", "/api/meta").catch((e) => {
      metaPromise = null;
      throw e;
    }));
  },
  health: () => request("GET", "/api/health"),
  createRun: (config) => request("POST", "/api/runs", { body: config }),
  preview: (config) => request("POST", "/api/preview", { body: config }),
  listRuns: (query) => request("GET", "/api/runs", { query }),
  getRun: (id) => request("GET", `/api/runs/${encodeURIComponent(id)}`),
  updateRun: (id, patch) => request("PATCH", `/api/runs/${encodeURIComponent(id)}`, { body: patch }),
  deleteRun: (id) => request("DELETE", `/api/runs/${encodeURIComponent(id)}`),
  cancelRun: (id) => request("POST", `/api/runs/${encodeURIComponent(id)}/cancel`),
  rerun: (id) => request("POST", `/api/runs/${encodeURIComponent(id)}/rerun`),
  signals: (id, { channels, t0, t1, maxPoints } = {}) =>
    request("GET", `/api/runs/${encodeURIComponent(id)}/signals`, {
      query: { channels: channels && channels.join(","), t0, t1, max_points: maxPoints },
    }),
  exportUrl: (id, fmt) => `/api/runs/${encodeURIComponent(id)}/export.${fmt}`,
  pointsUrl: (id, fmt) => `/api/runs/${encodeURIComponent(id)}/points.${fmt}`,
  listModels: (query) => request("GET", "/api/models", { query }),
  getModel: (id) => request("GET", `/api/models/${encodeURIComponent(id)}`),
  // identity and admin
  me: () => request("GET", "/api/auth/me"),
  login: (username, password) => request("POST", "/api/auth/login", { body: { username, password } }),
  logout: () => request("POST", "/api/auth/logout"),
  changePassword: (current, next) =>
    request("POST", "/api/auth/password", { body: { current_password: current, new_password: next } }),
  users: () => request("GET", "/api/users"),
  addUser: (username, password, role) => request("POST", "/api/users", { body: { username, password, role } }),
  setRole: (username, role) => request("PATCH", `/api/users/${encodeURIComponent(username)}`, { body: { role } }),
  resetPassword: (username, password) =>
    request("PUT", `/api/users/${encodeURIComponent(username)}/password`, { body: { new_password: password } }),
  removeUser: (username) => request("DELETE", `/api/users/${encodeURIComponent(username)}`),
  audit: (query) => request("GET", "/api/audit", { query }),
  tokens: () => request("GET", "/api/tokens"),
  createToken: (name, role) => request("POST", "/api/tokens", { body: { name, role } }),
  revokeToken: (id) => request("DELETE", `/api/tokens/${encodeURIComponent(id)}`),
  auditCsvUrl: (query) => "/api/audit.csv" + queryString(query),
  deletedRuns: () => request("GET", "/api/admin/deleted-runs"),
  restoreRun: (id) => request("POST", `/api/runs/${encodeURIComponent(id)}/restore`),
  deletedDatasets: () => request("GET", "/api/admin/deleted-datasets"),
  restoreDataset: (id) => request("POST", `/api/datasets/${encodeURIComponent(id)}/restore`),
  retention: () => request("GET", "/api/admin/retention"),
  setRetention: (days) => request("PUT", "/api/admin/retention", { body: { retention_days: days } }),
  tune: (body) => request("POST", "/api/tuner", { body }),
  datasets: (query) => request("GET", "/api/datasets", { query }),
  uploadDataset: (form) => request("POST", "/api/datasets", { form }),
  getDataset: (id) => request("GET", `/api/datasets/${encodeURIComponent(id)}`),
  datasetSignals: (id, maxPoints = 2000) =>
    request("GET", `/api/datasets/${encodeURIComponent(id)}/signals`, { query: { max_points: maxPoints } }),
  // live sessions
  lease: (id, token, takeover = false) =>
    request("POST", `/api/runs/${encodeURIComponent(id)}/lease`, {
      headers: token ? { "X-Lease-Token": token } : {},
      query: takeover ? { takeover: "true" } : undefined,
    }),
  command: (id, token, cmd) =>
    request("POST", `/api/runs/${encodeURIComponent(id)}/commands`, { body: cmd, headers: { "X-Lease-Token": token || "" } }),
  stop: (id, token) =>
    request("POST", `/api/runs/${encodeURIComponent(id)}/stop`, { headers: token ? { "X-Lease-Token": token } : {} }),
  estop: (id, token) =>
    request("POST", `/api/runs/${encodeURIComponent(id)}/estop`, { headers: token ? { "X-Lease-Token": token } : {} }),
  liveState: (id) => request("GET", `/api/runs/${encodeURIComponent(id)}/live`),
  /** reset | acknowledge | pause | resume (POST), limits | ramps (PUT); returns the new live state. */
  liveAction: (id, token, action, body) =>
    request(["limits", "ramps"].includes(action) ? "PUT" : "POST", `/api/runs/${encodeURIComponent(id)}/${action}`, {
      body,
      headers: { "X-Lease-Token": token || "" },
    }),
};

/**
 * Open the run's WebSocket stream.  Handlers: onFrame(frame), onEvent(event), onEnd(end),
 * onClose(info).  Returns {close()}.  One socket per run view; the caller closes it on navigation.
 */
export function openStream(runId, { channels, onFrame, onEvent, onEnd, onClose, onOpen } = {}) {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  let url = `${proto}//${location.host}/api/runs/${encodeURIComponent(runId)}/stream`;
  if (channels && channels.length) url += "?channels=" + encodeURIComponent(channels.join(","));
  const ws = new WebSocket(url);
  let ended = false;
  let closedByUs = false;
  ws.onopen = () => onOpen && onOpen();
  ws.onmessage = (ev) => {
    let msg;
    try {
      msg = JSON.parse(ev.data);
    } catch {
      return;
    }
    if (msg.type === "frame") onFrame && onFrame(msg);
    else if (msg.type === "event") onEvent && onEvent(msg);
    else if (msg.type === "end") {
      ended = true;
      onEnd && onEnd(msg);
    }
  };
  ws.onclose = (ev) => onClose && onClose({ ended, byClient: closedByUs, code: ev.code, reason: ev.reason });
  ws.onerror = () => {}; // onclose follows; errors are reported there, not in the console
  return {
    close() {
      closedByUs = true;
      try {
        ws.close();
      } catch {
        /* already closed */
      }
    },
    get readyState() {
      return ws.readyState;
    },
  };
}
