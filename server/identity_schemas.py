"""Request and response models of the identity, token and admin endpoints."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel, Field

from engine_core import SingleLineText
from server.principal import Role


class LoginIn(BaseModel):
    username: str = Field(min_length=1, max_length=64)
    password: str = Field(min_length=1, max_length=1000)


class Me(BaseModel):
    username: str
    role: Role
    via: str
    auth_enabled: bool
    csrf_token: str | None = None


class UserPublic(BaseModel):
    username: str
    role: Role
    created_at: datetime
    url: str = Field(description="this user's URL (GET it as an admin)")


class UserCreate(BaseModel):
    username: str = Field(min_length=1, max_length=64)
    password: str = Field(min_length=10, max_length=1000)
    role: Role


class PasswordChange(BaseModel):
    """A user's change of their own password."""

    current_password: str = Field(min_length=1, max_length=1000)
    new_password: str = Field(min_length=10, max_length=1000)


class PasswordReset(BaseModel):
    """An admin's reset of another user's password (their sessions end; they log in with it)."""

    new_password: str = Field(min_length=10, max_length=1000)


class UserUpdate(BaseModel):
    role: Role


class TokenCreate(BaseModel):
    name: SingleLineText = Field(default="", max_length=100)
    role: Role | None = None


class TokenPublic(BaseModel):
    id: str
    username: str
    name: str
    role: Role
    created_at: datetime
    revoked_at: datetime | None
    url: str = Field(description="this token's URL (GET it as its owner or an admin)")


class TokenCreated(TokenPublic):
    token: str = Field(description="the secret; shown only in this response")


class AuditEntry(BaseModel):
    id: int
    at: datetime
    actor: str
    role: str
    via: str
    source: str
    action: str
    target: str
    detail: dict[str, Any]


class AuditPage(BaseModel):
    items: list[AuditEntry]
    total: int
    limit: int
    offset: int


class Retention(BaseModel):
    retention_days: float = Field(ge=0.0, le=3650.0, description="deleted runs are purged after this many days")


class DeletedDataset(BaseModel):
    id: str
    name: str
    created_by: str
    deleted_at: datetime
    deleted_by: str | None
    purge_at: datetime


class DeletedRun(BaseModel):
    id: str
    kind: str
    label: str
    created_by: str
    deleted_at: datetime
    deleted_by: str | None
    purge_at: datetime
