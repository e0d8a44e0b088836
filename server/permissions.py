"""Who may call an endpoint: one FastAPI dependency per route, declared in its decorator.

``dependencies=[require("engineer", audit="run.delete", owner=True)]`` says: an engineer or
higher (401 without credentials, 403 with too low a role); for an engineer or operator the
run (or dataset) in the path must be their own; a successful call writes one ``run.delete``
audit entry.  A caller refused with 403 on a state-changing endpoint is recorded as well, under
the distinct action ``refused.<action>`` (who, from where, what was refused and why), so the
state-change entries stay exactly one per change that happened; so is a request refused by a
quota (429, whether the dependency's early check or the service's locked one refused it), with
``status`` 429 and the quota's setting as ``field`` in its detail.
``dependencies=[public()]`` marks an endpoint anyone may call.  Every route of the app must
carry one of the two (``tests/server/test_auth_matrix.py`` enumerates the routes).

Credentials, in order: ``Authorization: Bearer ebt_...`` (a personal API token: no CSRF
check, a script holds it, not the browser), then the session cookie, whose state-changing
requests must echo the session's CSRF token in ``X-CSRF-Token``.  When authentication is
off (a loopback server by default) every caller is the implicit local admin.
"""

from __future__ import annotations

import logging
import secrets
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Any

from fastapi import Depends, WebSocket
from starlette.concurrency import run_in_threadpool
from starlette.requests import HTTPConnection

from server import audit as audit_log
from server.db import DatasetRow, RunRow
from server.errors import ApiError, Forbidden, TooManyRequests, Unauthorized, websocket_refusal
from server.principal import LOCAL_USER, ROLE_RANK, Principal, set_principal
from server.quotas import check_active_runs, check_stored_bytes
from server.settings import Settings

log = logging.getLogger(__name__)

SESSION_COOKIE = "eb_session"
CSRF_COOKIE = "eb_csrf"
#: What ``require(..., quota=(...))`` may name: each checks the caller's use before the endpoint runs.
QUOTA_CHECKS = {"active_runs": check_active_runs, "stored_bytes": check_stored_bytes}
CSRF_HEADER = "X-CSRF-Token"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


@dataclass(frozen=True)
class Permission:
    """What a route declared: the lowest role (``None`` = public), its audit action, ownership, quota."""

    role: str | None
    audit: str | None = None
    owner: bool = False
    quota: tuple[str, ...] = ()  # names in QUOTA_CHECKS
    reads_only: bool = False  # an unsafe method that changes nothing (a POST that computes), so no audit entry


def client_address(conn: HTTPConnection) -> str:
    return conn.client.host if conn.client else ""


def authenticate(conn: HTTPConnection) -> Principal | None:
    """The caller's principal, ``None`` if it sent no credentials; raises 401/403 on bad ones."""
    principal, csrf = identify(conn)
    check_csrf(conn, csrf)
    return principal


def check_csrf(conn: HTTPConnection, csrf: str | None) -> None:
    """403 unless a state-changing request of a session (``csrf`` = its token) echoes the token in the header."""
    if csrf is not None and conn.scope["type"] == "http" and conn.scope["method"] not in SAFE_METHODS:
        sent = conn.headers.get(CSRF_HEADER, "")
        if not (sent and secrets.compare_digest(sent, csrf)):
            raise Forbidden(f"missing or wrong {CSRF_HEADER} header (cross-site request refused)", field=CSRF_HEADER)


def identify(conn: HTTPConnection) -> tuple[Principal | None, str | None]:
    """Who the credentials name and, for a session cookie, its CSRF token (not checked here); 401 on bad ones."""
    settings: Settings = conn.app.state.settings
    if not settings.auth_enabled:
        return LOCAL_USER, None
    identity = conn.app.state.identity
    auth = conn.headers.get("authorization")
    if auth:
        scheme, _, token = auth.partition(" ")
        principal = identity.token_principal(token.strip()) if scheme.lower() == "bearer" else None
        if principal is None:
            raise Unauthorized("the API token is invalid, revoked or its owner was removed", field="Authorization")
        return principal, None
    session_id = conn.cookies.get(SESSION_COOKIE)
    if session_id:
        found = identity.session_principal(session_id)
        if found is None:
            raise Unauthorized("the session has expired or was ended; log in again", field="session")
        return found
    return None, None


def _owner_check(conn: HTTPConnection, principal: Principal, action: str | None) -> None:
    if principal.has("admin"):
        return
    for param, model, noun in (("run_id", RunRow, "run"), ("dataset_id", DatasetRow, "dataset")):
        key = conn.path_params.get(param)
        if key is None:
            continue
        with conn.app.state.service.db.read() as s:
            row = s.get(model, key)
        if row is None or row.deleted_at is not None or row.created_by == principal.username:
            return  # a missing (or deleted) one is the route's 404
        if action == "run.cancel" and isinstance(row, RunRow) and row.kind == "live" and principal.has("operator"):
            return  # any operator may end a live session (cancel); it is recorded. Relabel or delete stays the owner's
        raise Forbidden(
            f"{noun} {key} belongs to {row.created_by or 'nobody'}; only its owner or an admin may change it", field=param
        )


def _quota_check(conn: HTTPConnection, principal: Principal, quotas: tuple[str, ...]) -> None:
    settings: Settings = conn.app.state.settings
    if not settings.auth_enabled:
        return
    db = conn.app.state.service.db
    for name in quotas:
        QUOTA_CHECKS[name](db, settings, principal.username)


def is_audited_refusal(exc: BaseException) -> bool:
    """A 403, or a 429 of a per-user quota (``field`` names its ``quota_*`` setting; a login throttle is not one)."""
    if isinstance(exc, Forbidden):
        return True
    return isinstance(exc, TooManyRequests) and (exc.field or "").startswith("quota_")


def _record_refusal(conn: HTTPConnection, who: Principal | None, action: str, exc: ApiError) -> None:
    """Write the ``refused.<action>`` entry of a 403 or a quota's 429 (the refusal stands even if the log cannot be written)."""
    extra = {} if isinstance(exc, Forbidden) else {"status": exc.status}
    try:
        audit_log.record_named(
            conn.app.state.service.db,
            who.username if who else "-",
            who.role if who else "-",
            who.via if who else "-",
            client_address(conn),
            f"refused.{action}",
            str(next(iter(conn.path_params.values()), "")),
            method=conn.scope.get("method", ""),
            path=conn.url.path,
            field=exc.field,
            reason=exc.message[:300],
            **extra,
        )
    except Exception:
        log.exception("could not record a refused %s", action)


def require(
    role: str, *, audit: str | None = None, owner: bool = False, quota: tuple[str, ...] = (), reads_only: bool = False
) -> Any:
    """Dependency: the caller needs at least ``role``; see the module docstring."""
    if role not in ROLE_RANK:
        raise ValueError(f"unknown role {role!r}")
    unknown = set(quota) - set(QUOTA_CHECKS)
    if unknown:
        raise ValueError(f"unknown quota(s) {sorted(unknown)}")
    permission = Permission(role, audit, owner, quota, reads_only)

    async def dependency(conn: HTTPConnection) -> AsyncIterator[Principal]:
        who: Principal | None = None
        try:
            who, csrf = identify(conn)
            check_csrf(conn, csrf)
            principal = who
            if principal is None:
                raise Unauthorized(
                    "authentication required: log in, or send Authorization: Bearer <API token>", field="Authorization"
                )
            if not principal.has(role):
                raise Forbidden(f"this needs the {role} role; {principal.username} is {principal.role}", field="role")
            if owner:
                _owner_check(conn, principal, audit)
            if quota:
                _quota_check(conn, principal, quota)
        except ApiError as exc:
            if is_audited_refusal(exc) and audit is not None and conn.scope["type"] == "http":
                await run_in_threadpool(_record_refusal, conn, who, audit, exc)
            if isinstance(conn, WebSocket):  # accepted, told why, then closed 4000 + status (not a bare HTTP 403)
                raise await websocket_refusal(conn, exc.status, exc.code, exc.message, exc.field) from exc
            raise
        set_principal(principal)
        if permission.audit is None or conn.scope["type"] != "http":
            yield principal
            return
        entry = audit_log.PendingAudit(
            principal, client_address(conn), permission.audit, str(next(iter(conn.path_params.values()), ""))
        )
        audit_log.begin(entry)
        try:
            yield principal
        except (Forbidden, TooManyRequests) as exc:  # refused by the endpoint itself (a token above its owner's role, a quota)
            if is_audited_refusal(exc):
                await run_in_threadpool(_record_refusal, conn, principal, permission.audit, exc)
            raise
        audit_log.finish(conn.app.state.service.db, entry)  # not reached when the endpoint raised

    dependency.permission = permission  # type: ignore[attr-defined]
    return Depends(dependency, scope="function")


def public() -> Any:
    """Dependency marking an endpoint anyone may call (credentials, when sent, still identify the caller)."""

    async def dependency(conn: HTTPConnection) -> None:
        try:
            principal = authenticate(conn) if conn.scope["type"] == "http" and conn.scope["method"] in SAFE_METHODS else None
        except ApiError:
            principal = None
        if principal is not None:
            set_principal(principal)

    dependency.permission = Permission(None)  # type: ignore[attr-defined]
    return Depends(dependency)


def declared_permission(dependencies: list[Any]) -> Permission | None:
    """The :class:`Permission` among a route's dependencies (``route.dependant.dependencies``), if any."""
    for dep in dependencies:
        perm = getattr(dep.call, "permission", None)
        if isinstance(perm, Permission):
            return perm
    return None


@dataclass(frozen=True)
class RouteInfo:
    """One endpoint of the app as the router serves it, with what it declared."""

    path: str
    methods: frozenset[str]
    websocket: bool
    name: str
    permission: Permission | None


def iter_routes(app: Any) -> list[RouteInfo]:
    """Every HTTP and WebSocket endpoint of ``app`` (through included routers), mounts excluded."""
    from fastapi.routing import APIRoute, APIWebSocketRoute
    from starlette.routing import Mount, Route

    out: list[RouteInfo] = []

    def walk(routes: list[Any], prefix_of: Any, extra: list[Any]) -> None:
        for r in routes:
            inner = getattr(r, "original_router", None)
            if inner is not None:  # FastAPI >= 0.16x keeps included routers as branches
                ctx = r.include_context
                walk(inner.routes, ctx.path_for, [*extra, *ctx.dependencies])
                continue
            if isinstance(r, Mount):
                continue
            deps = [*extra, *getattr(r, "dependencies", [])]
            perm = next((p for d in deps if isinstance(p := getattr(d.dependency, "permission", None), Permission)), None)
            path = prefix_of(r) if prefix_of else r.path
            if isinstance(r, APIWebSocketRoute):
                out.append(RouteInfo(path, frozenset(), True, r.name, perm))
            elif isinstance(r, APIRoute | Route):
                out.append(RouteInfo(path, frozenset(r.methods or ()), False, r.name, perm))

    walk(app.router.routes, None, [])
    return out
