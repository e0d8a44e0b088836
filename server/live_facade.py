"""Live sessions over REST: cancel, lease, commands, stop, state and the other session actions.

When the history is PostgreSQL shared by replicas, a session runs on the replica that started it;
a request that reaches another replica is forwarded there (:meth:`LiveFacade.serve_forwarded`
answers it on the owner).

**Idempotent actions.** Stop, e-stop, cancel, lease release, pause and resume may be repeated: once one
has taken effect, the same request again answers 2xx with the same state.  A stop or e-stop of a session
that has ended answers the session's final status (``stopped``, ``e_stopped``, ``tripped``, ...); an
e-stop of a session already in its safe state answers ``e_stopped``; a cancel of a cancelled run answers
``cancelled``; a release when no lease is held (with or without a token of one given back or lapsed, or
after the session ended) is a 204; a pause of a paused session or a resume of a running one answers the
unchanged state.  Pause and resume hold and release a live *sequence* (its dwell clock): a session without
one refuses both (409 on ``sequence``).  Renewing the lease with its own token needs no ``takeover``;
taking a held lease without its token does, whoever asks (the token, not the name, says who holds it).
An action on a run that is not a live session is a 409 ``wrong_kind``.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel

from server import audit
from server import live_schemas as LS
from server import schemas as S
from server.db import ACTIVE_STATUSES, RunRow
from server.errors import Conflict, WrongKind
from server.principal import current_principal
from server.run_context import RunContext

#: The request body of each live action that has one (forwarded between replicas as JSON).
_LIVE_ACTION_BODIES: dict[str, type[BaseModel]] = {"reset": LS.ResetIn, "limit": LS.LimitIn, "ramps": LS.RampsIn}


class LiveFacade:
    """The live-session requests of the REST API, run here or forwarded to the replica that runs the session."""

    def __init__(self, ctx: RunContext) -> None:
        self.ctx = ctx

    def cancel(self, run_id: str, token: str | None = None) -> S.RunStatusPublic:
        """Cancel a queued/running job (a live session is stopped); idempotent: a cancelled run answers ``cancelled``.

        A live session whose lease is held is cancelled only with its ``token``, as it is stopped (the
        E-stop is what anyone may press); found in review: a bare cancel ended a leased session.
        """
        row = self.ctx.row(run_id)
        if row.status == "cancelled":
            audit.unchanged()  # idempotent: nothing changed, no entry
            return S.RunStatusPublic(id=run_id, status="cancelled")
        if row.status not in ACTIVE_STATUSES:
            raise Conflict(f"run {run_id} is already {row.status}", field="status")
        if (owner := self._live_elsewhere(row)) is not None:
            return S.RunStatusPublic.model_validate(self._forward(owner, run_id, "cancel", {"token": token}))
        if self.ctx.live.get(run_id) is not None:
            self.ctx.live.stop(run_id, token, "cancel", by=current_principal().username)
        elif not self.ctx.jobs.cancel(run_id) and not (
            self.ctx.replicas is not None and self.ctx.replicas.cancel_elsewhere(run_id)
        ):
            raise Conflict(f"run {run_id} is not active in this server", field="status")
        return S.RunStatusPublic(id=run_id, status="cancelling")

    def _live_elsewhere(self, row: RunRow) -> str | None:
        """The replica that runs live session ``row`` when another replica does (PostgreSQL replicas), else ``None``."""
        if self.ctx.replicas is None or row.kind != "live" or row.status not in ACTIVE_STATUSES:
            return None
        if row.replica_id in (None, self.ctx.replicas.id) or self.ctx.live.get(row.id) is not None:
            return None
        return row.replica_id

    def _forward(self, owner: str, run_id: str, action: str, args: dict[str, Any]) -> Any:
        assert self.ctx.replicas is not None
        return self.ctx.replicas.forward_live(owner, run_id, action, args)

    def serve_forwarded(self, action: str, run_id: str, args: dict[str, Any]) -> dict[str, Any]:
        """Answer a live-session request another replica forwarded here (the session runs here)."""
        token = args.get("token")
        out: S.RunStatusPublic | S.DemandPublic | LS.LiveStatePublic
        if action == "lease":
            lease, previous = self._lease_here(run_id, token, takeover=bool(args["takeover"]))
            return {**lease.model_dump(mode="json"), "previous": previous}
        if action == "release":
            self.release(run_id, token)
            return {}
        if action == "cancel":
            out = self.cancel(run_id, token)
        elif action == "command":
            out = self.command(run_id, token, S.LiveCommandIn.model_validate(args["body"]))
        elif action == "stop":
            out = self.stop(run_id, token, emergency=bool(args["emergency"]))
        elif action == "state":
            out = self.live_state(run_id)
        else:
            body = _LIVE_ACTION_BODIES[action].model_validate(args["body"]) if action in _LIVE_ACTION_BODIES else None
            out = self.live_action(run_id, token, action, body)
        return out.model_dump(mode="json")

    def _live_or_conflict(self, run_id: str) -> None:
        row = self.ctx.row(run_id)
        _require_live(row)
        if self.ctx.live.get(run_id) is None:
            raise Conflict(f"live session {run_id} is {row.status}", field="status")

    def _ended(self, row: RunRow) -> bool:
        """Whether live session ``row`` has ended (and is stored): what a repeated stop or release finds."""
        _require_live(row)
        return self.ctx.live.get(row.id) is None and row.status not in ACTIVE_STATUSES

    def lease(self, run_id: str, token: str | None, *, takeover: bool = False) -> S.LeasePublic:
        if (owner := self._live_elsewhere(self.ctx.row(run_id))) is not None:
            out = dict(self._forward(owner, run_id, "lease", {"token": token, "takeover": takeover}))
            previous = out.pop("previous")
            lease = S.LeasePublic.model_validate(out)
        else:
            lease, previous = self._lease_here(run_id, token, takeover=takeover)
        entry = audit.pending()
        if entry is not None and previous not in (None, lease.holder):
            entry.detail = {"takeover_from": previous}
        elif previous == lease.holder and token is not None:
            audit.unchanged()  # the holder's console renewing its lease every few seconds: not a change of hands
        return lease

    def _lease_here(self, run_id: str, token: str | None, *, takeover: bool) -> tuple[S.LeasePublic, str | None]:
        """Take or renew the lease of a session this replica runs; also returns who held it before."""
        self._live_or_conflict(run_id)
        holder = current_principal().username
        previous = self.ctx.live.lease_holder(run_id)
        tok, _ = self.ctx.live.lease(run_id, token, holder, takeover=takeover)
        return S.LeasePublic(token=tok, expires_in_s=self.ctx.settings.live_lease_s, holder=holder), previous

    def release(self, run_id: str, token: str | None) -> None:
        """Give the lease back; idempotent (no lease held, or the session ended: nothing to do)."""
        row = self.ctx.row(run_id)
        if (owner := self._live_elsewhere(row)) is not None:
            self._forward(owner, run_id, "release", {"token": token})
            return
        if self._ended(row):
            return  # the lease ended with the session
        self._live_or_conflict(run_id)
        self.ctx.live.release(run_id, token)

    def command(self, run_id: str, token: str | None, cmd: S.LiveCommandIn) -> S.DemandPublic:
        audit.note(**cmd.model_dump(mode="json", exclude_unset=True))
        if (owner := self._live_elsewhere(self.ctx.row(run_id))) is not None:
            args = {"token": token, "body": cmd.model_dump(mode="json", exclude_none=True)}
            return S.DemandPublic.model_validate(self._forward(owner, run_id, "command", args))
        self._live_or_conflict(run_id)
        return S.DemandPublic(**self.ctx.live.command(run_id, token, by=current_principal().username, **cmd.model_dump()))

    def stop(self, run_id: str, token: str | None, *, emergency: bool) -> S.RunStatusPublic:
        """Stop or e-stop; idempotent: a session that has ended answers its final status."""
        row = self.ctx.row(run_id)
        if (owner := self._live_elsewhere(row)) is not None:
            args = {"token": token, "emergency": emergency}
            return S.RunStatusPublic.model_validate(self._forward(owner, run_id, "stop", args))
        if self._ended(row):
            audit.unchanged()  # a repeated stop changes nothing: no entry (any operator could write e-stop records)
            return S.RunStatusPublic.model_validate({"id": run_id, "status": row.status})
        self._live_or_conflict(run_id)
        status = self.ctx.live.stop(run_id, token, "emergency" if emergency else "operator", by=current_principal().username)
        return S.RunStatusPublic.model_validate({"id": run_id, "status": status})

    def live_state(self, run_id: str) -> LS.LiveStatePublic:
        """A running session's state; an ended one's final state from its stored summary."""
        row = self.ctx.row(run_id)
        _require_live(row)
        if (owner := self._live_elsewhere(row)) is not None:
            return LS.LiveStatePublic.model_validate(self._forward(owner, run_id, "state", {}))
        if self.ctx.live.get(run_id) is not None:
            return self.ctx.live.state(run_id)
        s = row.summary
        return LS.LiveStatePublic(
            state="ended",
            safe_cause="",
            safe_detail="",
            tail_done=False,
            time_s=row.sim_duration_s,
            readouts={"speed_rpm": s["final_speed_rpm"]} if "final_speed_rpm" in s else {},
            lease_held=False,
            demand={},
            mode_pair="",
            engine_control=None,
            ranges={},
            ramps=LS.RampsIn(),
            limits=[],
            alarms=[LS.AlarmPublic(**a) for a in s.get("alarms", [])],
            transitions=[LS.TransitionPublic(**t) for t in s.get("transitions", [])],
        )

    def live_action(self, run_id: str, token: str | None, action: str, body: Any = None) -> LS.LiveStatePublic:
        """Reset, acknowledge, pause, resume, a limit edit or a ramp edit; returns the new state."""
        if body is not None:
            audit.note(**body.model_dump(mode="json", exclude_unset=True))
        if (owner := self._live_elsewhere(self.ctx.row(run_id))) is not None:
            args = {"token": token, "body": None if body is None else body.model_dump(mode="json")}
            return LS.LiveStatePublic.model_validate(self._forward(owner, run_id, action, args))
        self._live_or_conflict(run_id)
        by = current_principal().username  # the person, in the session's log and the stream
        if action == "reset":
            self.ctx.live.reset(run_id, token, acknowledge=body.acknowledge, by=by)
        elif action == "acknowledge":
            self.ctx.live.acknowledge(run_id, token, by=by)
        elif action in ("pause", "resume"):
            self.ctx.live.pause(run_id, token, paused=action == "pause", by=by)
        elif action == "limit":
            self.ctx.live.set_limit(run_id, token, body, by=by)
        elif action == "ramps":
            self.ctx.live.set_ramps(run_id, token, body, by=by)
        elif action == "skip":
            self.ctx.live.skip_step(run_id, token, by=by)
        return self.ctx.live.state(run_id)


def _require_live(row: RunRow) -> None:
    """A 409 ``wrong_kind`` unless ``row`` is a live session."""
    if row.kind != "live":
        raise WrongKind(row.id, row.kind, "live")
