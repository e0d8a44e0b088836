// Who is logged in: the login page, the user chip in the header and role-dependent visibility.
// The role is put on <body data-role>; style.css hides what the role may not use (a viewer sees
// no console or run controls, an engineer no live-session controls). The server enforces the
// same rules on every request: hiding is for the user, not the defence.
import { api } from "./api.js";
import { $, el, humanize } from "./ui.js";

export const session = { user: null, required: false };

export async function loadUser() {
  try {
    session.user = await api.me();
    session.required = !!session.user.auth_enabled;
  } catch (e) {
    if (e.status !== 401) throw e;
    session.user = null;
    session.required = true;
  }
  applyRole();
  return session.user;
}

export function applyRole() {
  const u = session.user;
  document.body.dataset.role = u ? u.role : "anonymous";
  const chip = $("#user-chip");
  if (!chip) return;
  if (!u || !session.required) {
    chip.replaceChildren(u ? el("span", { class: "muted", text: "local user" }) : "");
    return;
  }
  const out = el("button", { class: "btn small", id: "logout", text: "Log out" });
  out.addEventListener("click", async () => {
    try {
      await api.logout();
    } catch {
      /* the session may already be gone */
    }
    session.user = null;
    applyRole();
    location.hash = "#/login";
  });
  chip.replaceChildren(
    el("a", { id: "user-name", href: "#/account", title: "Your API tokens", text: u.username }),
    el("span", { class: "role-badge", id: "user-role", text: u.role }),
    out,
  );
}

export function renderLogin(root, query) {
  const next = query.get("next") || "#/bench";
  const user = el("input", { id: "login-username", name: "username", autocomplete: "username", required: true });
  const pass = el("input", {
    id: "login-password",
    name: "password",
    type: "password",
    autocomplete: "current-password",
    required: true,
  });
  const msg = el("div", { class: "form-error", id: "login-msg", role: "alert" });
  const submit = el("button", { class: "btn primary", id: "login-submit", type: "submit", text: "Log in" });
  const form = el(
    "form",
    { class: "panel login-form", id: "login-form", novalidate: true },
    el("h2", { text: "Log in to EngineBench" }),
    el("label", { for: "login-username", text: "User name" }),
    user,
    el("label", { for: "login-password", text: "Password" }),
    pass,
    el("div", { class: "btn-row" }, submit),
    msg,
    el("p", { class: "muted", text: "Accounts are made by an admin (Users page or `enginebench users add`)." }),
  );
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    msg.textContent = "";
    submit.disabled = true;
    try {
      session.user = await api.login(user.value.trim(), pass.value);
      session.required = true;
      applyRole();
      location.hash = next.startsWith("#/") ? next : "#/bench";
    } catch (e) {
      msg.textContent = humanize(e);
      pass.select();
    } finally {
      submit.disabled = false;
    }
  });
  root.append(form);
  user.focus();
}
