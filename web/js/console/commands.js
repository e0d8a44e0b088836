// Sending the operator's commands (POST /live/command): one at a time, later ones merged while one is
// on its way, each refusal shown at its control; and the unload interlock, which holds a command that
// would unload the dyno under load until the operator confirms it in a dialog.
import { api } from "../api.js";
import { el, fmt, humanize, setFieldError } from "../ui.js";

/** Why `cmd` would unload the dyno under load (the server's interlock, seen from the last sample), or null. */
function unloadReason(st, cmd) {
  const lim = st.live && st.live.unload_interlock;
  const cur = st.live && st.live.demand && st.live.demand.dyno_mode;
  if (!lim || !cmd.dyno_mode || cmd.dyno_mode === cur || cmd.dyno_mode === "speed") return null;
  if (cmd.dyno_mode === "torque" && !(cmd.load_torque_nm !== undefined && Math.abs(cmd.load_torque_nm) <= lim.torque_nm))
    return null;
  const absorbed = st.lastDynoTorque ?? 0,
    speed = st.lastSpeed ?? 0;
  if (Math.abs(absorbed) <= lim.torque_nm && speed <= lim.speed_rpm) return null;
  const what =
    cmd.dyno_mode === "off" ? "Dyno off unloads the engine" : `Torque control at ${cmd.load_torque_nm} Nm drops the load`;
  return `${what} at ${fmt(speed, 0)} rpm with ${fmt(absorbed, 1)} Nm absorbed (the interlock holds above ${lim.torque_nm} Nm or ${lim.speed_rpm} rpm).`;
}

/** The interlock's dialog: `ask(cmd, message)` opens it; `onConfirm(cmd)` and `onCancel()` answer. */
function interlockDialog({ onConfirm, onCancel }) {
  const text = el("p", { id: "interlock-message" });
  const yes = el("button", { class: "btn danger", id: "interlock-confirm", text: "Unload the dyno" });
  const no = el("button", { class: "btn", id: "interlock-cancel", text: "Cancel" });
  const node = el(
    "dialog",
    { class: "interlock-dialog", id: "interlock-dialog", "aria-labelledby": "interlock-title" },
    el("h2", { id: "interlock-title", text: "Unload the dyno under load?" }),
    text,
    el("p", { class: "small muted", text: "Nothing then holds the engine's speed but the overspeed limit." }),
    el("div", { class: "btn-row" }, no, yes),
  );
  let pending = null;
  yes.addEventListener("click", () => {
    const cmd = pending;
    pending = null;
    node.close();
    if (cmd) onConfirm(cmd);
  });
  node.addEventListener("close", () => {
    if (pending === null) return;
    pending = null; // cancelled (button or Esc): nothing was sent
    onCancel();
  });
  no.addEventListener("click", () => node.close());
  return {
    node,
    ask(cmd, message) {
      pending = cmd;
      text.textContent = message;
      if (!node.open) node.showModal();
      no.focus(); // the safe choice has the focus
    },
  };
}

/**
 * The command path. `byCmd` maps a command's keys to their fields (refusals are shown there);
 * `onAccepted(demand)` gets the server's answer; `onCancelled()` runs when the operator cancels an
 * unload. Returns `send(cmd)`, `drop()` (forget the queued command) and `dialog` (to mount).
 */
export function commander(store, { byCmd, onAccepted, onCancelled }) {
  const { st } = store;
  let sending = null,
    queued = null;
  const dialog = interlockDialog({
    onConfirm: (cmd) => {
      store.sessionMsg.textContent = "";
      send({ ...cmd, confirm: true });
    },
    onCancel: () => {
      store.sessionMsg.textContent = "Cancelled: the dyno keeps its mode.";
      onCancelled();
    },
  });
  function refused(cmd, e) {
    if (e.field === "confirm" && e.status === 409 && !cmd.confirm) {
      dialog.ask(cmd, humanize(e));
      return;
    }
    const target = byCmd[e.field] || (e.field === "X-Lease-Token" ? null : byCmd[Object.keys(cmd)[0]]);
    if (target) setFieldError(target, humanize(e));
    else store.sessionMsg.textContent = humanize(e);
  }
  function send(cmd) {
    if (!st.running || st.tripped || st.stopping) return;
    const unload = cmd.confirm ? null : unloadReason(st, cmd);
    if (unload) {
      dialog.ask(cmd, unload); // the server would refuse it (409 on confirm) without the operator's confirmation
      return;
    }
    for (const k of Object.keys(cmd)) if (byCmd[k]) setFieldError(byCmd[k], "");
    if (sending) {
      queued = { ...(queued || {}), ...cmd };
      return;
    }
    sending = api
      .command(st.runId, st.token, cmd)
      .then(onAccepted)
      .catch((e) => refused(cmd, e))
      .finally(() => {
        sending = null;
        if (queued) {
          const q = queued;
          queued = null;
          send(q);
        }
      });
  }
  return { send, drop: () => (queued = null), dialog: dialog.node };
}
