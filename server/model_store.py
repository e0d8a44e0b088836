"""Stored models: the list (filtered by run and method) and one model with its document."""

from __future__ import annotations

from typing import Any

from sqlalchemy import func, tuple_
from sqlmodel import col, select

from server import schemas as S
from server.cursor import decode_cursor, encode_cursor, list_scope
from server.db import Database, ModelRow
from server.errors import NotFound, Unprocessable


def model_fields(m: ModelRow) -> dict[str, Any]:
    """Id, name, type and operating point of a stored model, read from its document."""
    d = m.data if isinstance(m.data, dict) else {}
    op = d.get("operating_point") or {}
    u0 = (d.get("model") or {}).get("u_offset") if isinstance(d.get("model"), dict) else None
    throttle = op.get("throttle_deg", u0)
    report = (d.get("model") or {}).get("report") or {} if isinstance(d.get("model"), dict) else {}
    fit = d.get("fit_percent_validation", report.get("fit_percent_validation"))
    return {
        "id": m.id,
        "run_id": m.run_id,
        "name": m.name,
        "created_at": m.created_at,
        "method": d.get("method"),
        "throttle_deg": None if throttle is None else float(throttle),
        "speed_rpm": None if op.get("speed_rpm") is None else float(op["speed_rpm"]),
        "fit_percent": None if fit is None else float(fit),
        "order": report.get("order"),
        "source": (d.get("source") or {}).get("kind", "run"),
    }


def model_summary(m: ModelRow) -> S.ModelSummary:
    """A stored model's list item."""
    return S.ModelSummary(**model_fields(m))


#: The models' one order, as a cursor sort key of :mod:`server.cursor`.
_SORT = "-created_at"


class ModelStore:
    """Reads of the stored models."""

    def __init__(self, db: Database) -> None:
        self.db = db

    def list_models(
        self, *, run_id: str | None, method: str | None, limit: int, offset: int, cursor: str | None = None
    ) -> S.ModelList:
        """Stored models, newest first (ties by id, descending), optionally of one run and/or one method.

        Pages by ``offset``, or after a keyset ``cursor`` (:mod:`server.cursor`, the run list's, sort ``-created_at``).
        """
        if cursor is not None and offset:
            raise Unprocessable("give either offset or cursor, not both", field="cursor")
        conds: list[Any] = [ModelRow.run_id == run_id] if run_id else []
        if method:
            conds.append(col(ModelRow.data)["method"].as_string() == method)
        page_conds = list(conds)
        if cursor is not None:
            created_at, after_id = decode_cursor(cursor, _SORT, list_scope(run_id=run_id, method=method))
            page_conds.append(tuple_(col(ModelRow.created_at), col(ModelRow.id)) < tuple_(created_at, after_id))
        with self.db.read() as session:
            total = session.exec(select(func.count()).select_from(ModelRow).where(*conds)).one()
            stmt = select(ModelRow).where(*page_conds).order_by(col(ModelRow.created_at).desc(), col(ModelRow.id).desc())
            rows = list(session.exec(stmt.offset(offset).limit(limit + 1)).all())
        has_more = len(rows) > limit
        rows = rows[:limit]
        next_cursor = (
            encode_cursor(_SORT, rows[-1].created_at, rows[-1].id, list_scope(run_id=run_id, method=method)) if has_more else None
        )
        return S.ModelList(
            items=[model_summary(m) for m in rows],
            total=int(total),
            has_more=has_more,
            next_cursor=next_cursor,
            limit=limit,
            offset=offset,
        )

    def get_model(self, model_id: str) -> S.ModelPublic:
        """One stored model with its document; a 404 when there is none."""
        with self.db.read() as session:
            m = session.get(ModelRow, model_id)
        if m is None:
            raise NotFound(f"no model with id {model_id!r}", field="id")
        return S.ModelPublic(**model_fields(m), data=m.data)
