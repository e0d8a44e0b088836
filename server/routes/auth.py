"""``/api/auth`` (log in, log out, who am I) and ``/api/tokens`` (personal API tokens)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from server import audit
from server import identity_schemas as I
from server.errors import ApiError, Conflict
from server.permissions import CSRF_COOKIE, SESSION_COOKIE, client_address, public, require
from server.principal import current_principal
from server.users import USERNAME_RE, Identity, TokenInfo

router = APIRouter(prefix="/api", tags=["auth"])


def _identity(request: Request) -> Identity:
    identity: Identity = request.app.state.identity
    return identity


def _token(info: TokenInfo) -> I.TokenPublic:
    return I.TokenPublic(
        id=info.id,
        username=info.username,
        name=info.name,
        role=info.role,
        created_at=info.created_at,
        revoked_at=info.revoked_at,
        url=f"/api/tokens/{info.id}",
    )


def cookie_secure(request: Request) -> bool:
    """Whether the session cookies carry ``Secure``: setting ``cookie_secure``, ``auto`` = the request is HTTPS."""
    setting = request.app.state.settings.cookie_secure
    return setting == "true" or (setting == "auto" and request.url.scheme == "https")


@router.post(
    "/auth/login",
    dependencies=[public()],
    responses={
        401: {"description": "Wrong user name or password (the message does not say which)"},
        409: {"description": "Authentication is off on this server: there is nothing to log in to"},
        429: {},
    },
)
async def login(body: I.LoginIn, request: Request, response: Response) -> I.Me:
    """Check the password and open a session (HttpOnly, SameSite=Strict cookie; CSRF token in the body)."""
    if not request.app.state.settings.auth_enabled:
        # it used to open a session and answer auth_enabled: true on a server without authentication
        raise Conflict(
            "authentication is off on this server (everyone is its implicit local user): log in is not needed", field="auth"
        )
    identity, db, source = _identity(request), request.app.state.service.db, client_address(request)
    try:
        new = await run_in_threadpool(identity.login, body.username, body.password, source)
    except ApiError as exc:
        if exc.status == 429:
            raise  # throttled: no password was checked, and an unbounded flood of rows would bury the real failures
        # the name as typed is the attacker's text: one that no account could have is logged escaped
        # (no bidi reordering, no forged lines, no spreadsheet formula in the audit export)
        typed = body.username[:64]
        shown = typed if USERNAME_RE.match(typed) else ascii(typed)
        await run_in_threadpool(
            audit.record_named, db, shown, "-", "session", source, "auth.login_failed", shown, reason=exc.code
        )
        raise
    await run_in_threadpool(audit.record, db, new.principal, source, "auth.login", new.principal.username)
    secure = cookie_secure(request)
    max_age = int(identity.session_ttl_s)
    response.set_cookie(SESSION_COOKIE, new.session_id, max_age=max_age, httponly=True, samesite="strict", secure=secure)
    response.set_cookie(CSRF_COOKIE, new.csrf_token, max_age=max_age, httponly=False, samesite="strict", secure=secure)
    return I.Me(
        username=new.principal.username, role=new.principal.role, via="session", auth_enabled=True, csrf_token=new.csrf_token
    )


@router.post("/auth/logout", status_code=204, dependencies=[require("viewer", audit="auth.logout")])
def logout(request: Request) -> Response:
    session_id = request.cookies.get(SESSION_COOKIE)
    if session_id:
        _identity(request).logout(session_id)
    response = Response(status_code=204)
    secure = cookie_secure(request)
    response.delete_cookie(SESSION_COOKIE, httponly=True, samesite="strict", secure=secure)
    response.delete_cookie(CSRF_COOKIE, samesite="strict", secure=secure)
    return response


@router.post(
    "/auth/password",
    status_code=204,
    dependencies=[require("viewer", audit="auth.password")],
    responses={403: {}, 409: {}, 422: {}, 429: {}},
)
def change_password(body: I.PasswordChange, request: Request) -> Response:
    """Change the caller's own password (the current one is required); their other sessions end."""
    p = current_principal()
    if p.via == "local":
        raise Conflict("authentication is off (a loopback server's implicit local user): there is no password", field="auth")
    keep = request.cookies.get(SESSION_COOKIE) if p.via == "session" else None
    _identity(request).change_password(
        p.username, body.current_password, body.new_password, client_address(request), keep_session=keep
    )
    return Response(status_code=204)


@router.get("/auth/me", dependencies=[require("viewer")], responses={401: {}})
def me(request: Request) -> I.Me:
    """The caller; 401 when authentication is on and the caller has not logged in."""
    p = current_principal()
    csrf = request.cookies.get(CSRF_COOKIE) if p.via == "session" else None
    return I.Me(
        username=p.username, role=p.role, via=p.via, auth_enabled=request.app.state.settings.auth_enabled, csrf_token=csrf
    )


@router.get("/tokens", dependencies=[require("viewer")])
def list_tokens(request: Request, all_users: Annotated[bool, Query(alias="all")] = False) -> list[I.TokenPublic]:
    """The caller's tokens (an admin may ask for everyone's with ``all=true``)."""
    p = current_principal()
    who = None if (all_users and p.has("admin")) else p.username
    return [_token(t) for t in _identity(request).list_tokens(who)]


@router.post(
    "/tokens",
    status_code=201,
    dependencies=[require("viewer", audit="token.create")],
    responses={
        201: {"headers": {"Location": {"description": "the new token's URL", "schema": {"type": "string"}}}},
        403: {},
        409: {"description": "Authentication is off on this server: API tokens are not needed"},
    },
)
def create_token(body: I.TokenCreate, request: Request, response: Response) -> I.TokenCreated:
    """A new token with a role no higher than the caller's; its secret is in this response only, its URL in ``Location``."""
    entry = audit.pending()
    if entry is not None:
        entry.detail = {"role": body.role or current_principal().role, "name": body.name}
    info, secret = _identity(request).create_token(current_principal(), body.name, body.role)
    created = I.TokenCreated(**_token(info).model_dump(), token=secret)
    response.headers["Location"] = created.url
    return created


@router.get("/tokens/{token_id}", dependencies=[require("viewer")], responses={404: {}})
def get_token(token_id: str, request: Request) -> I.TokenPublic:
    """One of the caller's tokens (an admin may read anyone's); another user's is a 404, as a missing one. No secret."""
    return _token(_identity(request).get_token(token_id, current_principal()))


@router.delete("/tokens/{token_id}", dependencies=[require("viewer", audit="token.revoke")], responses={404: {}})
def revoke_token(token_id: str, request: Request) -> I.TokenPublic:
    return _token(_identity(request).revoke_token(token_id, current_principal()))
