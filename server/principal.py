"""Who is calling: the :class:`Principal` of a request, the role order, and the request's principal.

Roles are ordered: ``viewer`` < ``engineer`` < ``operator`` < ``admin``; a role allows all a
lower one does.  The authentication dependency (:mod:`server.permissions`) sets the request's
principal in a context variable, so services can attribute what they store (``created_by``)
without every signature carrying it.  Outside a request, and on a loopback server without
authentication, the principal is :data:`LOCAL_USER`.
"""

from __future__ import annotations

from contextvars import ContextVar
from dataclasses import dataclass
from typing import Literal

Role = Literal["viewer", "engineer", "operator", "admin"]
ROLES: tuple[Role, ...] = ("viewer", "engineer", "operator", "admin")
ROLE_RANK: dict[str, int] = {r: i for i, r in enumerate(ROLES)}


@dataclass(frozen=True)
class Principal:
    """An authenticated caller: user name, effective role, and how it authenticated."""

    username: str
    role: Role
    via: Literal["local", "session", "token"]
    token_id: str | None = None

    def has(self, role: str) -> bool:
        """Whether this principal's role is at least ``role``."""
        return ROLE_RANK[self.role] >= ROLE_RANK[role]


#: The implicit single user of a loopback server without authentication (README: "local user").
LOCAL_USER = Principal(username="local", role="admin", via="local")

_current: ContextVar[Principal] = ContextVar("enginebench_principal", default=LOCAL_USER)


def current_principal() -> Principal:
    """The principal of the request being served (``LOCAL_USER`` outside one)."""
    return _current.get()


def set_principal(principal: Principal) -> None:
    """Set the request's principal (called by the authentication dependency only)."""
    _current.set(principal)
