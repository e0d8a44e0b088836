"""Shared set-up of the authentication tests: an app with authentication on and one user per role."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from fastapi import FastAPI
from fastapi.testclient import TestClient

PASSWORD = "correct-horse-42"
ROLES = ("viewer", "engineer", "operator", "admin")


@dataclass
class Caller:
    """One way of calling as one user: its headers (cookie + CSRF token, or bearer token)."""

    username: str | None
    role: str | None
    via: str
    headers: dict[str, str] = field(default_factory=dict)
    cookies: dict[str, str] = field(default_factory=dict)

    def request(self, client: TestClient, method: str, path: str, **kw: Any) -> Any:
        headers = {**self.headers, **kw.pop("headers", {})}
        client.cookies.clear()
        for k, v in self.cookies.items():
            client.cookies.set(k, v)
        try:
            return client.request(method, path, headers=headers, **kw)
        finally:
            client.cookies.clear()

    def ws_headers(self) -> dict[str, str]:
        h = {k: v for k, v in self.headers.items() if k == "Authorization"}
        if self.cookies:
            h["Cookie"] = "; ".join(f"{k}={v}" for k, v in self.cookies.items())
        return h


def add_users(app: FastAPI, names: dict[str, str]) -> None:
    for username, role in names.items():
        app.state.identity.add_user(username, PASSWORD, role)


def login(client: TestClient, username: str, role: str, password: str = PASSWORD) -> Caller:
    client.cookies.clear()
    r = client.post("/api/auth/login", json={"username": username, "password": password})
    assert r.status_code == 200, r.text
    cookies = {k: v for k, v in client.cookies.items()}
    client.cookies.clear()
    return Caller(username, role, "cookie", {"X-CSRF-Token": r.json()["csrf_token"]}, cookies)


def token_caller(client: TestClient, session: Caller, role: str | None = None) -> tuple[Caller, str]:
    r = session.request(client, "POST", "/api/tokens", json={"name": "test", **({"role": role} if role else {})})
    assert r.status_code == 201, r.text
    body = r.json()
    return Caller(session.username, body["role"], "token", {"Authorization": f"Bearer {body['token']}"}), body["id"]
