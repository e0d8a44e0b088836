// The control lease seen from the console's side: a session this tab held before a reload is
// re-attached with its saved token (web/js/session.js keeps it), and live sessions this tab did not
// start (another tab, a script) are listed with Take control, Take over (from their holder, who is
// told) and Stop.
import { api, ApiError } from "../api.js";
import { el, humanize } from "../ui.js";
import { held } from "../session.js";

/** Attach to run `id` with the lease `lease()` returns; a refusal is written into `msg`. */
async function takeControl(store, life, id, lease, msg) {
  let token;
  try {
    token = (await lease()).token;
  } catch (e) {
    msg.textContent = humanize(e);
    return e;
  }
  try {
    const run = await api.getRun(id);
    await life.backfill(undefined, id);
    await life.attach(run, token);
  } catch (e) {
    store.st.running = false;
    store.refreshButtons();
    msg.textContent = humanize(e);
  }
  return null;
}

function otherSessionRow(store, life, r) {
  const take = el("button", {
    class: "btn small",
    text: "Take control",
    title: "Attach this console (needs the control lease to be free)",
  });
  const end = el("button", {
    class: "btn small",
    text: "Stop",
    title: "End the session normally (allowed while nobody holds the lease)",
  });
  const msg = el("div", { class: "form-error" });
  const li = el(
    "li",
    {},
    el("a", { href: `#/runs/${r.id}`, text: r.label || r.id.slice(0, 8) }),
    el("span", { class: "muted", text: ` started ${new Date(r.created_at).toLocaleTimeString()} ` }),
    take,
    " ",
    end,
    msg,
  );
  take.addEventListener("click", async () => {
    msg.textContent = "";
    const refused = await takeControl(store, life, r.id, () => api.lease(r.id, null), msg);
    // someone else controls it: offer an explicit takeover
    if (refused && refused.status === 409 && !li.querySelector(".take-over")) {
      const over = el("button", {
        class: "btn small danger take-over",
        text: "Take over",
        title: "Take control from its holder (they are told)",
      });
      over.addEventListener("click", () => takeControl(store, life, r.id, () => api.lease(r.id, null, true), msg));
      msg.after(over);
    }
  });
  end.addEventListener("click", async () => {
    msg.textContent = "";
    try {
      await api.stop(r.id, null);
      li.remove();
    } catch (e) {
      msg.textContent = humanize(e);
    }
  });
  return li;
}

/** Live sessions this tab did not start: take control or stop them (in the session info line). */
async function listOtherSessions(store, life) {
  let list;
  try {
    list = await api.listRuns({ kind: "live", status: "running", limit: 20, sort: "-created_at" });
  } catch {
    return;
  }
  if (!list.items.length || store.st.running) return;
  store.sessionInfo.replaceChildren(
    el("div", { text: `${list.items.length} live session(s) running without this console:` }),
    el(
      "ul",
      { class: "run-list", id: "other-sessions" },
      list.items.map((r) => otherSessionRow(store, life, r)),
    ),
  );
}

/** At load: re-attach the session this tab held (or show how it ended), else list the others. */
export async function reattach(store, life) {
  // a session this tab started before a reload: reattach (lease renewal with the saved token)
  const saved = held.get();
  if (saved && saved.id) {
    try {
      const run = await api.getRun(saved.id);
      if (run.status === "running") {
        await life.backfill(undefined, run.id);
        await life.attach(run, saved.token);
      } else await life.showEnded(run.id);
    } catch (e) {
      held.clear();
      // a short session (a sequence at a high real-time factor) can end while this page attaches to it:
      // the lease is refused (409 on status)
      if (e instanceof ApiError && e.field === "status") await life.showEnded(saved.id);
    }
  }
  if (!store.st.running) await listOtherSessions(store, life);
}
