"""Admin endpoints: users and roles, the audit log (JSON and CSV), deleted runs, retention."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated

from fastapi import APIRouter, Query, Request, Response
from fastapi.responses import StreamingResponse

from server import audit
from server import identity_schemas as I
from server.permissions import require
from server.query_params import utc_time
from server.retention import Retention
from server.users import Identity, UserInfo

router = APIRouter(prefix="/api", tags=["admin"])


def _identity(request: Request) -> Identity:
    identity: Identity = request.app.state.identity
    return identity


def _retention(request: Request) -> Retention:
    retention: Retention = request.app.state.retention
    return retention


def _user(u: UserInfo) -> I.UserPublic:
    return I.UserPublic(username=u.username, role=u.role, created_at=u.created_at, url=f"/api/users/{u.username}")


Admin = [require("admin")]


@router.get("/users", dependencies=Admin)
def list_users(request: Request) -> list[I.UserPublic]:
    return [_user(u) for u in _identity(request).list_users()]


@router.post(
    "/users",
    status_code=201,
    dependencies=[require("admin", audit="user.create")],
    responses={
        201: {"headers": {"Location": {"description": "the new user's URL", "schema": {"type": "string"}}}},
        409: {},
        422: {},
    },
)
def add_user(body: I.UserCreate, request: Request, response: Response) -> I.UserPublic:
    """A new user; their URL in ``Location``."""
    entry = audit.pending()
    if entry is not None:
        entry.target, entry.detail = body.username, {"role": body.role}
    created = _user(_identity(request).add_user(body.username, body.password, body.role))
    response.headers["Location"] = created.url
    return created


@router.get("/users/{username}", dependencies=Admin, responses={404: {}})
def get_user(username: str, request: Request) -> I.UserPublic:
    return _user(_identity(request).get_user(username))


@router.patch("/users/{username}", dependencies=[require("admin", audit="user.set_role")], responses={404: {}, 409: {}})
def set_role(username: str, body: I.UserUpdate, request: Request) -> I.UserPublic:
    entry = audit.pending()
    if entry is not None:
        entry.detail = {"role": body.role}
    return _user(_identity(request).set_role(username, body.role))


@router.put(
    "/users/{username}/password",
    status_code=204,
    dependencies=[require("admin", audit="user.reset_password")],
    responses={404: {}, 422: {}},
)
def reset_password(username: str, body: I.PasswordReset, request: Request) -> Response:
    """Set another user's password; every session of theirs ends and every API token of theirs is revoked
    (their open streams close at the next credential check, within ``stream_auth_check_s``)."""
    _identity(request).reset_password(username, body.new_password)
    return Response(status_code=204)


@router.delete(
    "/users/{username}", status_code=204, dependencies=[require("admin", audit="user.remove")], responses={404: {}, 409: {}}
)
def remove_user(username: str, request: Request) -> Response:
    _identity(request).remove_user(username)
    return Response(status_code=204)


@router.get("/audit", dependencies=Admin)
def audit_log(
    request: Request,
    actor: Annotated[str | None, Query(max_length=64)] = None,
    action: Annotated[str | None, Query(max_length=64, description="action or its prefix, e.g. 'run.' or 'auth.login'")] = None,
    target: Annotated[str | None, Query(max_length=200)] = None,
    after: datetime | None = None,
    before: datetime | None = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=10_000_000)] = 0,
) -> I.AuditPage:
    """Audit entries, newest first, filtered by actor, action (prefix), target and time."""
    q = audit.AuditQuery(actor, action, target, utc_time(after, "after"), utc_time(before, "before"), limit, offset)
    rows, total = audit.query(request.app.state.service.db, q)
    items = [I.AuditEntry.model_validate(r, from_attributes=True) for r in rows]
    return I.AuditPage(items=items, total=total, limit=limit, offset=offset)


@router.get("/audit.csv", dependencies=Admin, response_class=StreamingResponse, responses={200: {"content": {"text/csv": {}}}})
def audit_csv(
    request: Request,
    actor: Annotated[str | None, Query(max_length=64)] = None,
    action: Annotated[str | None, Query(max_length=64)] = None,
    target: Annotated[str | None, Query(max_length=200)] = None,
    after: datetime | None = None,
    before: datetime | None = None,
) -> StreamingResponse:
    """The filtered audit log as CSV, oldest first (streamed a page at a time)."""
    q = audit.AuditQuery(actor, action, target, utc_time(after, "after"), utc_time(before, "before"))
    return StreamingResponse(
        audit.csv_lines(request.app.state.service.db, q),
        media_type="text/csv",
        headers={"Content-Disposition": 'attachment; filename="enginebench-audit.csv"'},
    )


@router.get("/admin/deleted-runs", dependencies=Admin)
def deleted_runs(request: Request) -> list[I.DeletedRun]:
    return [
        I.DeletedRun(
            id=r.id,
            kind=r.kind,
            label=r.label,
            created_by=r.created_by,
            deleted_at=r.deleted_at if r.deleted_at is None or r.deleted_at.tzinfo else r.deleted_at.replace(tzinfo=UTC),  # type: ignore[arg-type]
            deleted_by=r.deleted_by,
            purge_at=purge,
        )
        for r, purge in _retention(request).deleted()
    ]


@router.post("/runs/{run_id}/restore", status_code=204, dependencies=[require("admin", audit="run.restore")], responses={404: {}})
def restore_run(run_id: str, request: Request) -> Response:
    """Undo a delete within the retention period."""
    _retention(request).restore(run_id)
    return Response(status_code=204)


@router.get("/admin/deleted-datasets", dependencies=Admin)
def deleted_datasets(request: Request) -> list[I.DeletedDataset]:
    return [
        I.DeletedDataset(
            id=r.id,
            name=r.name,
            created_by=r.created_by,
            deleted_at=r.deleted_at if r.deleted_at is None or r.deleted_at.tzinfo else r.deleted_at.replace(tzinfo=UTC),  # type: ignore[arg-type]
            deleted_by=r.deleted_by,
            purge_at=purge,
        )
        for r, purge in _retention(request).deleted_datasets()
    ]


@router.post(
    "/datasets/{dataset_id}/restore",
    status_code=204,
    dependencies=[require("admin", audit="dataset.restore")],
    responses={404: {}},
)
def restore_dataset(dataset_id: str, request: Request) -> Response:
    """Undo a dataset's delete within the retention period."""
    _retention(request).restore_dataset(dataset_id)
    return Response(status_code=204)


@router.get("/admin/retention", dependencies=Admin)
def get_retention(request: Request) -> I.Retention:
    return I.Retention(retention_days=_retention(request).retention_days())


@router.put("/admin/retention", dependencies=[require("admin", audit="admin.retention")])
def set_retention(body: I.Retention, request: Request) -> I.Retention:
    entry = audit.pending()
    if entry is not None:
        entry.detail = {"retention_days": body.retention_days}
    return I.Retention(retention_days=_retention(request).set_retention_days(body.retention_days))
