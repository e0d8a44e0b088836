"""Accounts, browser sessions and personal API tokens.

* Passwords are hashed with Argon2id (``argon2-cffi``, RFC 9106 parameters); hashes are
  upgraded on login when the parameters change.
* A browser session is a random 256-bit id in an ``HttpOnly; SameSite=Strict`` cookie; the
  database keeps only its sha256 and the session's CSRF token, which the page must echo in
  ``X-CSRF-Token`` on every state-changing request (a synchroniser token: it does not rely on
  the Origin header, and a cross-site page can neither read it nor set the header without a
  preflight the server never grants).
* A personal API token (``ebt_<id>_<secret>``) is shown once; the database keeps its sha256.
  Its role is at most its owner's, and its effective role is the lower of the two, so lowering
  a user's role lowers their tokens at once.  Revoking takes effect on the next request.
* Failed logins are throttled per (user name, client address) pair, and per address with a
  higher bound (429 with ``Retry-After``): a user whose password is being guessed locks out
  only the guesser's address for that name, and a second user behind the same address (a
  proxy, a lab's NAT) can still log in until that address's own, higher bound is reached.

Tokens and session ids are high-entropy random strings, so a plain sha256 is the right
stored form for them (a slow hash protects only guessable secrets such as passwords).
"""

from __future__ import annotations

import hashlib
import re
import secrets
import threading
import time
from dataclasses import dataclass
from datetime import datetime, timedelta

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from sqlmodel import Field, Session, SQLModel, col, select

from server import audit
from server.db import Database, utcnow
from server.errors import Conflict, Forbidden, NotFound, TooManyRequests, Unauthorized, Unprocessable
from server.principal import ROLE_RANK, ROLES, Principal, Role
from server.throttle import Throttle

USERNAME_RE = re.compile(r"^[a-z0-9][a-z0-9._-]{0,63}$")
MIN_PASSWORD_CHARS = 10
#: A principal looked up from a session or token is reused for this long [s] (revocations and role
#: changes through this server clear the cache at once; this bounds changes made by the CLI).
PRINCIPAL_CACHE_S = 5.0


class UserRow(SQLModel, table=True):
    """An account."""

    __tablename__ = "users"

    username: str = Field(primary_key=True, max_length=64)
    role: str = Field(max_length=16)
    password_hash: str = Field(max_length=200)
    created_at: datetime = Field(default_factory=utcnow)


class SessionRow(SQLModel, table=True):
    """A browser session (the cookie's sha256)."""

    __tablename__ = "sessions"

    id_sha256: str = Field(primary_key=True, max_length=64)
    username: str = Field(index=True, foreign_key="users.username", max_length=64)
    csrf_token: str = Field(max_length=64)
    created_at: datetime = Field(default_factory=utcnow)
    expires_at: datetime


class TokenRow(SQLModel, table=True):
    """A personal API token (its sha256)."""

    __tablename__ = "api_tokens"

    id: str = Field(primary_key=True, max_length=16)
    username: str = Field(index=True, foreign_key="users.username", max_length=64)
    name: str = Field(default="", max_length=100)
    role: str = Field(max_length=16)
    secret_sha256: str = Field(max_length=64)
    created_at: datetime = Field(default_factory=utcnow)
    revoked_at: datetime | None = None


@dataclass(frozen=True)
class UserInfo:
    username: str
    role: Role
    created_at: datetime


@dataclass(frozen=True)
class TokenInfo:
    id: str
    username: str
    name: str
    role: Role
    created_at: datetime
    revoked_at: datetime | None


@dataclass(frozen=True)
class NewSession:
    """What login hands the browser: the cookie value (never stored) and the CSRF token."""

    session_id: str
    csrf_token: str
    principal: Principal
    expires_at: datetime


def _sha256(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def check_role(role: str, field: str = "role") -> Role:
    if role not in ROLE_RANK:
        raise Unprocessable(f"{field}: one of {', '.join(ROLES)} (got {role!r})", field=field)
    return role  # type: ignore[return-value]


def check_username(username: str) -> str:
    if not USERNAME_RE.match(username):
        raise Unprocessable(
            "username: 1-64 characters a-z, 0-9, '.', '_', '-', starting with a letter or digit", field="username"
        )
    return username


def check_password(password: str, field: str = "password") -> str:
    if len(password) < MIN_PASSWORD_CHARS:
        raise Unprocessable(f"{field}: at least {MIN_PASSWORD_CHARS} characters", field=field)
    return password


class Identity:
    """Users, sessions and tokens on the app's database."""

    def __init__(
        self,
        db: Database,
        *,
        session_ttl_s: float = 12 * 3600.0,
        max_failures_per_user: int = 5,
        max_failures_per_address: int = 50,
    ) -> None:
        self.db = db
        self.session_ttl_s = session_ttl_s
        self.hasher = PasswordHasher()
        self.user_throttle = Throttle(max_failures_per_user)  # key: (user name, address)
        self.address_throttle = Throttle(max_failures_per_address)
        self._cache: dict[str, tuple[float, Principal | None, str | None]] = {}
        self._cache_lock = threading.Lock()
        # verifying against a fixed hash when the user does not exist keeps login timing uniform
        self._dummy_hash = self.hasher.hash(secrets.token_hex(16))

    def _forget(self) -> None:
        with self._cache_lock:
            self._cache.clear()

    # --- users --------------------------------------------------------------------------
    def add_user(self, username: str, password: str, role: str) -> UserInfo:
        check_username(username)
        check_role(role)
        check_password(password)
        row = UserRow(username=username, role=role, password_hash=self.hasher.hash(password))

        def _do(s: Session) -> None:
            if s.get(UserRow, username) is not None:
                raise Conflict(f"user {username!r} exists", field="username")
            s.add(row)

        self.db.write(_do)
        return UserInfo(username, role, row.created_at)  # type: ignore[arg-type]

    def list_users(self) -> list[UserInfo]:
        with self.db.read() as s:
            rows = s.exec(select(UserRow).order_by(col(UserRow.username))).all()
        return [UserInfo(r.username, r.role, r.created_at) for r in rows]  # type: ignore[arg-type]

    def get_user(self, username: str) -> UserInfo:
        """One user; a 404 naming ``username`` when there is none."""
        with self.db.read() as s:
            row = s.get(UserRow, username)
        if row is None:
            raise NotFound(f"no user {username!r}", field="username")
        return UserInfo(row.username, row.role, row.created_at)  # type: ignore[arg-type]

    def has_admin(self) -> bool:
        with self.db.read() as s:
            return s.exec(select(UserRow).where(UserRow.role == "admin")).first() is not None

    def set_role(self, username: str, role: str) -> UserInfo:
        check_role(role)

        def _do(s: Session) -> UserInfo:
            row = s.get(UserRow, username)
            if row is None:
                raise NotFound(f"no user {username!r}", field="username")
            if row.role == "admin" and role != "admin" and self._admins(s) == 1:
                raise Conflict("the last admin cannot lose the admin role", field="role")
            row.role = role
            s.add(row)
            return UserInfo(row.username, role, row.created_at)  # type: ignore[arg-type]

        info = self.db.write(_do)
        self._forget()
        return info

    def remove_user(self, username: str) -> None:
        def _do(s: Session) -> None:
            row = s.get(UserRow, username)
            if row is None:
                raise NotFound(f"no user {username!r}", field="username")
            if row.role == "admin" and self._admins(s) == 1:
                raise Conflict("the last admin cannot be removed", field="username")
            for model in (SessionRow, TokenRow):
                for r in s.exec(select(model).where(model.username == username)).all():
                    s.delete(r)
            s.delete(row)

        self.db.write(_do)
        self._forget()

    def change_password(self, username: str, current: str, new: str, client: str, keep_session: str | None) -> None:
        """A user's own change: ``current`` must be right (throttled as a login); ends their other sessions."""
        pair = f"{username}\x00{client}"
        wait = self.user_throttle.take(pair)
        if wait:
            raise TooManyRequests(
                f"too many wrong passwords; try again in {wait} s", field="current_password", retry_after_s=wait
            )
        with self.db.read() as s:
            user = s.get(UserRow, username)
        if user is None:
            self.user_throttle.give_back(pair)
            raise NotFound(f"no user {username!r}", field="username")
        try:
            self.hasher.verify(user.password_hash, current)
        except (VerificationError, InvalidHashError):
            raise Forbidden("current_password: wrong password", field="current_password") from None
        self.user_throttle.give_back(pair)
        self._set_password(username, new, keep_session)

    def reset_password(self, username: str, new: str) -> tuple[int, int]:
        """An admin's reset of another user's password: every session of that user ends and every API token
        of theirs is revoked (a reset is what an admin does when the account may be in someone else's hands).

        Their open WebSocket streams close at the stream's next credential check, as after a logout.
        Returns the numbers of sessions ended and tokens revoked (also in the audit entry's detail).
        """
        return self._set_password(username, new, None, revoke_tokens=True)

    def _set_password(self, username: str, new: str, keep_session: str | None, *, revoke_tokens: bool = False) -> tuple[int, int]:
        check_password(new, "new_password")
        keep = _sha256(keep_session) if keep_session else None
        new_hash = self.hasher.hash(new)

        def _do(s: Session) -> tuple[int, int]:
            row = s.get(UserRow, username)
            if row is None:
                raise NotFound(f"no user {username!r}", field="username")
            row.password_hash = new_hash
            s.add(row)
            ended = revoked = 0
            for r in s.exec(select(SessionRow).where(SessionRow.username == username)).all():
                if r.id_sha256 != keep:
                    s.delete(r)
                    ended += 1
            if revoke_tokens:
                now = utcnow()
                for t in s.exec(select(TokenRow).where(TokenRow.username == username)).all():
                    if t.revoked_at is None:
                        t.revoked_at = now
                        s.add(t)
                        revoked += 1
                entry = audit.pending()  # its row is added to this transaction right after this function
                if entry is not None and not entry.written:
                    entry.detail.update(sessions_ended=ended, tokens_revoked=revoked)
            return ended, revoked

        counts = self.db.write(_do)
        self._forget()
        return counts

    @staticmethod
    def _admins(s: Session) -> int:
        return len(s.exec(select(UserRow).where(UserRow.role == "admin")).all())

    # --- sessions -----------------------------------------------------------------------
    def login(self, username: str, password: str, client: str) -> NewSession:
        """Check the password (throttled) and open a session; raises 401 or 429."""
        pair = f"{username}\x00{client}"
        # each throttle counts this attempt before the password is checked (see Throttle.take)
        wait = self.user_throttle.take(pair)
        whom = f"for {username!r}"
        if not wait:
            wait = self.address_throttle.take(client)
            if wait:
                self.user_throttle.give_back(pair)
                whom = "from this address"
        if wait:
            raise TooManyRequests(f"too many failed logins {whom}; try again in {wait} s", field="username", retry_after_s=wait)
        with self.db.read() as s:
            user = s.get(UserRow, username)
        try:
            self.hasher.verify(user.password_hash if user else self._dummy_hash, password)
            ok = user is not None
        except (VerificationError, InvalidHashError):
            ok = False
        if not ok or user is None:
            raise Unauthorized("wrong user name or password", field="password")  # counted by both throttles already
        self.user_throttle.clear(pair)
        self.address_throttle.give_back(client)
        session_id, csrf = secrets.token_urlsafe(32), secrets.token_urlsafe(24)
        expires = utcnow() + timedelta(seconds=self.session_ttl_s)
        rehash = self.hasher.check_needs_rehash(user.password_hash)

        def _do(s: Session) -> None:
            s.add(SessionRow(id_sha256=_sha256(session_id), username=username, csrf_token=csrf, expires_at=expires))
            if rehash:
                row = s.get(UserRow, username)
                if row is not None:
                    row.password_hash = self.hasher.hash(password)
                    s.add(row)

        self.db.write(_do)
        return NewSession(session_id, csrf, Principal(username, user.role, "session"), expires)  # type: ignore[arg-type]

    def logout(self, session_id: str) -> None:
        def _do(s: Session) -> None:
            row = s.get(SessionRow, _sha256(session_id))
            if row is not None:
                s.delete(row)

        self.db.write(_do)
        self._forget()

    def session_principal(self, session_id: str) -> tuple[Principal, str] | None:
        """The principal and CSRF token of a live session cookie, or ``None``."""
        key = "s:" + _sha256(session_id)
        hit = self._cached(key)
        if hit is not None:
            return (hit[0], hit[1] or "") if hit[0] else None
        with self.db.read() as s:
            row = s.get(SessionRow, key[2:])
            user = s.get(UserRow, row.username) if row is not None else None
        expires = row.expires_at if row is not None else None
        if expires is not None and expires.tzinfo is None:
            expires = expires.replace(tzinfo=utcnow().tzinfo)
        if row is None or user is None or expires is None or expires <= utcnow():
            self._store(key, None, None)
            return None
        principal = Principal(user.username, user.role, "session")  # type: ignore[arg-type]
        self._store(key, principal, row.csrf_token)
        return principal, row.csrf_token

    # --- tokens -------------------------------------------------------------------------
    def create_token(self, owner: Principal, name: str, role: str | None) -> tuple[TokenInfo, str]:
        """A new token for ``owner`` (role at most the owner's); returns its info and the secret, shown once."""
        if owner.via == "local":
            raise Conflict(
                "authentication is off (a loopback server's implicit local user): API tokens are not needed", field="auth"
            )
        role = check_role(role or owner.role)
        if ROLE_RANK[role] > ROLE_RANK[owner.role]:
            raise Forbidden(f"role: a token cannot have a higher role than its owner ({owner.role})", field="role")
        token_id, secret = secrets.token_hex(6), secrets.token_urlsafe(32)
        row = TokenRow(id=token_id, username=owner.username, name=name, role=role, secret_sha256=_sha256(secret))
        audit.created(token_id)
        self.db.write(lambda s: s.add(row))
        info = TokenInfo(token_id, owner.username, name, role, row.created_at, None)
        return info, f"ebt_{token_id}_{secret}"

    def list_tokens(self, username: str | None) -> list[TokenInfo]:
        with self.db.read() as s:
            stmt = select(TokenRow).order_by(col(TokenRow.created_at).desc())
            if username is not None:
                stmt = stmt.where(TokenRow.username == username)
            rows = s.exec(stmt).all()
        return [TokenInfo(r.id, r.username, r.name, r.role, r.created_at, r.revoked_at) for r in rows]  # type: ignore[arg-type]

    def get_token(self, token_id: str, by: Principal) -> TokenInfo:
        """One of ``by``'s tokens (an admin's: anyone's); another user's is a 404, as a missing one."""
        with self.db.read() as s:
            row = s.get(TokenRow, token_id)
        if row is None or (row.username != by.username and not by.has("admin")):
            raise NotFound(f"no token {token_id!r}", field="id")
        return TokenInfo(row.id, row.username, row.name, row.role, row.created_at, row.revoked_at)  # type: ignore[arg-type]

    def revoke_token(self, token_id: str, by: Principal) -> TokenInfo:
        def _do(s: Session) -> TokenInfo:
            row = s.get(TokenRow, token_id)
            if row is None or (row.username != by.username and not by.has("admin")):
                raise NotFound(f"no token {token_id!r}", field="id")
            if row.revoked_at is None:
                row.revoked_at = utcnow()
                s.add(row)
            return TokenInfo(row.id, row.username, row.name, row.role, row.created_at, row.revoked_at)  # type: ignore[arg-type]

        info = self.db.write(_do)
        self._forget()
        return info

    def token_principal(self, token: str) -> Principal | None:
        """The principal of a bearer token, or ``None`` if it is unknown, revoked or its owner is gone."""
        parts = token.split("_", 2)
        if len(parts) != 3 or parts[0] != "ebt":
            return None
        key = "t:" + _sha256(token)
        hit = self._cached(key)
        if hit is not None:
            return hit[0]
        with self.db.read() as s:
            row = s.get(TokenRow, parts[1])
            user = s.get(UserRow, row.username) if row is not None else None
        principal = None
        if (
            row is not None
            and user is not None
            and row.revoked_at is None
            and secrets.compare_digest(row.secret_sha256, _sha256(parts[2]))
        ):
            role = min(row.role, user.role, key=ROLE_RANK.__getitem__)
            principal = Principal(user.username, role, "token", token_id=row.id)  # type: ignore[arg-type]
        self._store(key, principal, None)
        return principal

    # --- cache --------------------------------------------------------------------------
    def _cached(self, key: str) -> tuple[Principal | None, str | None] | None:
        with self._cache_lock:
            hit = self._cache.get(key)
        if hit is None or hit[0] < time.monotonic():
            return None
        return hit[1], hit[2]

    def _store(self, key: str, principal: Principal | None, csrf: str | None) -> None:
        with self._cache_lock:
            if len(self._cache) > 10_000:
                self._cache.clear()
            self._cache[key] = (time.monotonic() + PRINCIPAL_CACHE_S, principal, csrf)
