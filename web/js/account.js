// The caller's account: change the password; personal API tokens: create (the secret is shown once), list, revoke.
import { api } from "./api.js";
import { el, fmtDate, humanize, table, toast } from "./ui.js";
import { session } from "./auth.js";

const ROLES = ["viewer", "engineer", "operator", "admin"];

function passwordPanel(u) {
  const current = el("input", {
    id: "pw-current",
    type: "password",
    placeholder: "current password",
    autocomplete: "current-password",
  });
  const next = el("input", {
    id: "pw-new",
    type: "password",
    placeholder: "new password (10+ characters)",
    minlength: 10,
    autocomplete: "new-password",
  });
  const again = el("input", {
    id: "pw-again",
    type: "password",
    placeholder: "new password again",
    autocomplete: "new-password",
  });
  const save = el("button", { class: "btn primary", type: "submit", id: "pw-save", text: "Change password" });
  const msg = el("div", { class: "form-error", role: "alert", id: "pw-error" });
  const form = el(
    "form",
    { class: "panel", id: "password" },
    el("h2", { text: `Password of ${u.username}` }),
    el("p", { class: "muted", text: "Your other sessions end when you change it; API tokens stay (revoke them below)." }),
    el("div", { class: "filter-row" }, current, next, again, save),
    msg,
  );
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    msg.textContent = "";
    if (next.value !== again.value) {
      msg.textContent = "the new passwords differ";
      return;
    }
    if (next.value.length < 10) {
      msg.textContent = "new_password: at least 10 characters";
      return;
    }
    try {
      await api.changePassword(current.value, next.value);
      current.value = next.value = again.value = "";
      toast("Password changed; your other sessions ended", "ok");
    } catch (e) {
      msg.textContent = humanize(e);
    }
  });
  return form;
}

export async function renderAccount(root) {
  const u = session.user;
  const panel = el("section", { class: "panel", id: "tokens" });
  root.append(panel);
  if (!u || !session.required) {
    panel.append(
      el("h2", { text: "API tokens" }),
      el("p", { class: "muted", text: "Authentication is off on this server (loopback): scripts need no token." }),
    );
    return;
  }
  const name = el("input", { id: "token-name", placeholder: "what it is for, e.g. nightly CI", maxlength: 100 });
  const role = el(
    "select",
    { id: "token-role" },
    ROLES.slice(0, ROLES.indexOf(u.role) + 1).map((r) => el("option", { value: r, text: r, selected: r === u.role })),
  );
  const create = el("button", { class: "btn primary", id: "token-create", text: "Create token" });
  const secret = el("div", { id: "token-secret", class: "token-secret", hidden: true });
  const list = el("div", { id: "token-list" });

  async function load() {
    let tokens;
    try {
      tokens = await api.tokens();
    } catch (e) {
      list.replaceChildren(el("div", { class: "form-error", text: humanize(e) }));
      return;
    }
    const rows = tokens.map((t) => {
      const revoke = el("button", { class: "btn small danger", text: "Revoke", disabled: !!t.revoked_at, "data-token": t.id });
      revoke.addEventListener("click", async () => {
        try {
          await api.revokeToken(t.id);
          toast(`Token ${t.id} revoked`, "ok");
          load();
        } catch (e) {
          toast(humanize(e), "bad");
        }
      });
      return [t.id, t.name, t.role, fmtDate(t.created_at), t.revoked_at ? `revoked ${fmtDate(t.revoked_at)}` : "active", revoke];
    });
    list.replaceChildren(
      rows.length
        ? table(["Id", "Name", "Role", "Created", "State", ""], rows, { cls: "token-table" })
        : el("p", { class: "muted", text: "No tokens yet." }),
    );
  }
  create.addEventListener("click", async () => {
    try {
      const t = await api.createToken(name.value.trim(), role.value);
      secret.hidden = false;
      secret.replaceChildren(
        el("strong", { text: "Copy it now, it is not shown again: " }),
        el("code", { id: "token-value", text: t.token }),
      );
      name.value = "";
      load();
    } catch (e) {
      toast(humanize(e), "bad");
    }
  });
  root.prepend(passwordPanel(u));
  panel.append(
    el("h2", { text: `API tokens of ${u.username}` }),
    el("p", { class: "muted", text: "Scripts send Authorization: Bearer <token>. A token's role is at most yours." }),
    el("div", { class: "filter-row" }, name, role, create),
    secret,
    list,
  );
  await load();
}
