// Admin page: the accounts and their roles; add, set role, reset password, remove.
import { api } from "./api.js";
import { el, fmtDate, humanize, table, toast } from "./ui.js";
import { session } from "./auth.js";

const ROLES = ["viewer", "engineer", "operator", "admin"];
const roleSelect = (id, value) =>
  el(
    "select",
    { id },
    ROLES.map((r) => el("option", { value: r, text: r, selected: r === value })),
  );

export async function renderUsers(root) {
  const panel = el("section", { class: "panel", id: "users" });
  root.append(panel);
  if (!session.required) {
    panel.append(
      el("h2", { text: "Users" }),
      el("p", { class: "muted", text: "Authentication is off on this server (loopback): there is one implicit local user." }),
    );
    return;
  }
  const name = el("input", {
    id: "user-new-name",
    placeholder: "user name (a-z, 0-9, . _ -)",
    maxlength: 64,
    autocomplete: "off",
  });
  const password = el("input", {
    id: "user-new-password",
    type: "password",
    placeholder: "initial password (10+ characters)",
    minlength: 10,
    autocomplete: "new-password",
  });
  const role = roleSelect("user-new-role", "viewer");
  const add = el("button", { class: "btn primary", id: "user-add", type: "submit", text: "Add user" });
  const form = el("form", { class: "filter-row", id: "user-add-form" }, name, password, role, add);
  const msg = el("div", { class: "form-error", role: "alert", id: "users-error" });
  const list = el("div", { id: "user-list" });

  async function load() {
    let users;
    try {
      users = await api.users();
    } catch (e) {
      list.replaceChildren(el("div", { class: "form-error", text: humanize(e) }));
      return;
    }
    const rows = users.map((u) => {
      const sel = roleSelect(`role-${u.username}`, u.role);
      sel.addEventListener("change", async () => {
        try {
          await api.setRole(u.username, sel.value);
          u.role = sel.value;
          toast(`${u.username} is now ${sel.value}`, "ok");
        } catch (e) {
          toast(humanize(e), "bad");
          sel.value = u.role;
        }
      });
      const reset = el("button", { class: "btn small", text: "Reset password", "data-user": u.username, "data-action": "reset" });
      reset.addEventListener("click", () => resetPassword(u.username, reset));
      const remove = el("button", {
        class: "btn small danger",
        text: "Remove",
        "data-user": u.username,
        "data-action": "remove",
        disabled: u.username === session.user?.username,
      });
      remove.addEventListener("click", async () => {
        if (!confirm(`Remove ${u.username}? Their sessions and API tokens end; their runs stay.`)) return;
        try {
          await api.removeUser(u.username);
          toast(`${u.username} removed`, "ok");
          load();
        } catch (e) {
          toast(humanize(e), "bad");
        }
      });
      return [u.username, sel, fmtDate(u.created_at), el("div", { class: "btn-row" }, reset, remove)];
    });
    list.replaceChildren(table(["User", "Role", "Created", ""], rows, { cls: "user-table" }));
  }

  function resetPassword(username, button) {
    const input = el("input", {
      type: "password",
      id: `reset-${username}`,
      placeholder: "new password (10+ characters)",
      minlength: 10,
      autocomplete: "new-password",
    });
    const save = el("button", { class: "btn small primary", type: "submit", text: "Set" });
    const inline = el("form", { class: "filter-row inline-reset" }, input, save);
    inline.addEventListener("submit", async (ev) => {
      ev.preventDefault();
      try {
        await api.resetPassword(username, input.value);
        toast(`Password of ${username} set; their sessions ended and their API tokens were revoked`, "ok");
        inline.replaceWith(button);
      } catch (e) {
        toast(humanize(e), "bad");
      }
    });
    button.replaceWith(inline);
    input.focus();
  }

  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    msg.textContent = "";
    try {
      await api.addUser(name.value.trim(), password.value, role.value);
      toast(`${name.value.trim()} added as ${role.value}`, "ok");
      name.value = "";
      password.value = "";
      load();
    } catch (e) {
      msg.textContent = humanize(e);
    }
  });
  panel.append(
    el("h2", { text: "Users and roles" }),
    el("p", {
      class: "muted",
      text: "viewer: reads everything · engineer: runs, datasets, models (edits their own) · operator: an engineer who may take a live session's lease · admin: users, limits, everyone's runs, the audit log.",
    }),
    form,
    msg,
    list,
  );
  await load();
}
