"""Creating runs: validate a run document, store its row and start it (pool job, replica queue or live session).

A rerun is a creation from a stored run's config (a live session's from its action log, as a replay).
"""

from __future__ import annotations

import uuid
from typing import Any

from sqlalchemy import insert

from engine_core import LiveConfig, parse_run_config
from server import audit
from server import schemas as S
from server.db import ACTIVE_STATUSES, RunRow, utcnow
from server.errors import Conflict, Forbidden, NotFound, Unprocessable
from server.model_store import ModelStore
from server.principal import current_principal
from server.quotas import admit_run, check_live_sessions
from server.run_context import RunContext, refuse_nul
from server.version import code_version

_INSERT_RUN = insert(RunRow)


class RunCreation:
    """Create and rerun runs."""

    def __init__(self, ctx: RunContext, models: ModelStore) -> None:
        self.ctx = ctx
        self.models = models

    def create(self, doc: Any, *, rerun_of: str | None = None) -> S.RunCreated:
        """Validate a run document, store it and start it (pool job, or live session)."""
        ctx = self.ctx
        if ctx.datasets is not None:
            doc = ctx.datasets.resolve_run_document(doc)
        config = parse_run_config(self._resolve_models(doc), max_duration_s=ctx.settings.max_run_duration_s)
        engine_control = getattr(config, "engine_control", None)
        if getattr(config, "models", None) or (engine_control is not None and engine_control.models):
            # a wrong set of stored models is a 422 now, not a failed run later; the analysis stack is
            # imported here, on this path only, so the web server does not load it at start-up
            from engine_core import check_stored_models

            check_stored_models(config)
        ctx.live.rig.check_run(config)
        refuse_nul(config.label, "label")
        canonical = config.model_dump(mode="json")
        is_live = isinstance(config, LiveConfig) and config.kind == "live"  # a batch sequence is a LiveConfig too
        if is_live and not current_principal().has("operator"):
            raise Forbidden(
                "kind: starting a live session needs the operator role "
                f"({current_principal().username} is {current_principal().role})",
                field="kind",
            )
        if is_live and ctx.settings.auth_enabled:
            check_live_sessions(ctx.db, ctx.settings, current_principal().username)
        if ctx.replicas is not None and not is_live:
            ctx.replicas.check_queue()  # the queue is the database's, shared by the replicas
        else:
            (ctx.live if is_live else ctx.jobs).check_capacity()
        run_id = uuid.uuid4().hex
        # one Core INSERT with every column (the ORM unit of work and sqlmodel's __init__ cost ~4x more)
        values = {
            "id": run_id,
            "kind": config.kind,
            "status": "queued",
            "label": config.label,
            "notes": "",
            "config": canonical,
            "seed": config.seed,
            "code_version": code_version(),
            "rerun_of": rerun_of,
            "sweep_id": None,
            "created_at": utcnow(),
            "started_at": None,
            "finished_at": None,
            "wall_duration_s": None,
            "progress": 0.0,
            "progress_message": "",
            "reason": "",
            "summary": {},
            "events": [],
            "signals_file": None,
            "n_samples": 0,
            "sim_duration_s": 0.0,
            "signals_sha256": None,
            "signals_bytes": 0,
            "created_by": current_principal().username,
            "deleted_at": None,
            "deleted_by": None,
        }
        if is_live and ctx.replicas is not None:
            values["replica_id"] = ctx.replicas.id  # a live session runs where it was started
        audit.created(run_id)
        audit.note(kind=config.kind, label=config.label, seed=config.seed)  # the document itself is the run's config
        quota_user = current_principal().username if ctx.settings.auth_enabled else None

        def _insert(s: Any) -> None:
            if quota_user is not None:  # the quota's count and this insert in one locked transaction
                admit_run(s, ctx.settings, quota_user, live=is_live)
            s.execute(_INSERT_RUN, values)

        ctx.db.write(_insert)
        ctx.hub.open(run_id)
        try:
            if is_live:
                assert isinstance(config, LiveConfig)
                ctx.live.start(run_id, config)
            elif ctx.replicas is not None:
                ctx.replicas.announce()  # some replica (perhaps this one) claims it
            else:
                ctx.jobs.submit(run_id, canonical)
        except Exception as exc:
            self._fail_unstarted(run_id, str(exc))
            raise
        return S.RunCreated(
            id=run_id, kind=config.kind, status="queued", url=f"/api/runs/{run_id}", stream_url=f"/api/runs/{run_id}/stream"
        )

    def _resolve_models(self, doc: Any) -> Any:
        """Embed the stored models a validation or cruise run, or a live session's engine control,
        references by id (``model_ids``, ``engine_control.model_ids``)."""
        if (
            isinstance(doc, dict)
            and doc.get("kind") in ("live", "sequence", "replay")
            and isinstance(doc.get("engine_control"), dict)
        ):
            try:
                resolved = self._resolve_models({**doc["engine_control"], "kind": "cruise"})
            except Unprocessable as exc:
                raise Unprocessable(exc.message, field=f"engine_control.{exc.field}") from exc
            return {**doc, "engine_control": {k: v for k, v in resolved.items() if k != "kind"}}
        if not (isinstance(doc, dict) and doc.get("kind") in ("validation", "cruise")):
            return doc
        if not doc.get("model_ids"):
            if doc.get("models"):
                raise Unprocessable(
                    "models is filled in by the server from model_ids; send the stored models' ids "
                    "(GET /api/models) as model_ids",
                    field="models",
                )
            return doc
        ids = doc["model_ids"]
        if not isinstance(ids, list) or not all(isinstance(i, str) for i in ids):
            raise Unprocessable("model_ids must be a list of model ids (strings)", field="model_ids")
        models = []
        for k, model_id in enumerate(ids):
            try:
                models.append(self.models.get_model(model_id).data)
            except NotFound as exc:
                raise Unprocessable(f"no stored model with id {model_id!r}", field=f"model_ids.{k}") from exc
        from engine_core import with_stored_models  # see create(): only on the stored-model path

        return with_stored_models(doc, models)

    def _fail_unstarted(self, run_id: str, reason: str) -> None:
        self.ctx.db.update_run(run_id, status="failed", reason=reason)
        self.ctx.hub.publish_end(run_id, "failed")

    def rerun(self, run_id: str) -> S.RunCreated:
        """A new run with the same config (and therefore seed), under the run's current label."""
        row = self.ctx.row(run_id)
        if row.kind == "live":
            # a live run is rerun as a replay of what the operator did, not as a new unattended session
            if row.status in ACTIVE_STATUSES or "action_log" not in row.summary:
                raise Conflict(
                    f"live run {run_id} is {row.status}; it can be replayed once it has ended with its action log", field="status"
                )
            doc = {
                **row.config,
                "kind": "replay",
                "label": row.label,
                "replay_of": run_id,
                "action_log": row.summary["action_log"],
                "until_step": row.n_samples,
            }
            return self.create(doc, rerun_of=run_id)
        # a dataset's file is filled in again from dataset_id (the server's path is never part of a posted document)
        config = {k: v for k, v in row.config.items() if k != "dataset_file"}
        return self.create({**config, "label": row.label}, rerun_of=run_id)
