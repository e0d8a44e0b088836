"""Browser-test fixtures: one real server (fresh SQLite in a temp dir) and one headless Chromium per session.

Every page gets a route guard that aborts any request not addressed to 127.0.0.1 (proving the UI
needs no CDN) and collects console errors and page errors; a test fails if any were logged.
"""

from __future__ import annotations

import os
import re
import shutil
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import urlparse

import pytest

CHROMIUM = "/usr/bin/chromium"
SCREENSHOTS = Path(__file__).resolve().parents[2] / "test-artifacts" / "screenshots"
LAUNCH_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]

if not os.path.exists(CHROMIUM):
    pytest.skip(f"{CHROMIUM} is missing (install Debian's chromium package)", allow_module_level=True)

from playwright.sync_api import Browser, Page, sync_playwright  # noqa: E402


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    from server.testing import start_server, stop_server

    data = tmp_path_factory.mktemp("enginebench-web")
    proc, base_url = start_server(data, env={"ENGINEBENCH_MAX_WORKERS": "2"})
    try:
        yield base_url
    finally:
        stop_server(proc)


@pytest.fixture(scope="session")
def browser() -> Iterator[Browser]:
    with sync_playwright() as p:
        chromium = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=LAUNCH_ARGS)
        try:
            yield chromium
        finally:
            chromium.close()


@pytest.fixture(scope="session")
def screenshots() -> Path:
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    return SCREENSHOTS


_LEASE_URL = re.compile(r"/api/runs/[0-9a-f-]+/lease$")


def _lease_race(text: str, url: str) -> bool:
    """A lease renewal answered 409 because the session ended by itself while it was in flight.

    The server is right to refuse it (the session is gone) and the page handles it (it stops
    renewing), but Chromium logs every 4xx; only this one message on a lease URL is let through.
    """
    return "status of 409" in text and bool(_LEASE_URL.search(urlparse(url).path))


class PageErrors(list[str]):
    def check(self) -> None:
        assert not self, "browser console errors:\n" + "\n".join(self)


def _guarded_page(
    browser: Browser, base_url: str, width: int, height: int, *, bypass_csp: bool = True
) -> tuple[Page, PageErrors, list[str]]:
    # Playwright's wait_for_function compiles its string with eval, which the app's CSP (no 'unsafe-eval')
    # refuses; these tests bypass the CSP for that reason only. test_auth_pages.py runs the pages under it.
    context = browser.new_context(
        viewport={"width": width, "height": height}, base_url=base_url, accept_downloads=True, bypass_csp=bypass_csp
    )
    page = context.new_page()
    errors = PageErrors()
    blocked: list[str] = []

    def guard(route) -> None:  # type: ignore[no-untyped-def]
        host = urlparse(route.request.url).hostname
        if host == "127.0.0.1":
            route.continue_()
        else:
            blocked.append(route.request.url)
            route.abort()

    page.route("**/*", guard)
    page.on(
        "console",
        lambda msg: (
            errors.append(f"console.{msg.type}: {msg.text} ({msg.location.get('url', '')})")
            if msg.type == "error" and not _lease_race(msg.text, msg.location.get("url", ""))
            else None
        ),
    )
    page.on("pageerror", lambda exc: errors.append(f"pageerror: {exc}"))
    page.on(
        "response",
        lambda r: (
            errors.append(f"DEBUG {r.status} {r.request.method} {r.url} {r.request.post_data} -> {r.text()}")
            if r.status >= 400 and os.environ.get("EB_DEBUG")
            else None
        ),
    )
    return page, errors, blocked


def _checked_page(browser: Browser, server: str, width: int, height: int) -> Iterator[tuple[Page, PageErrors]]:
    """A guarded page; afterwards fail on requests that left 127.0.0.1 and on console errors."""
    page, errors, blocked = _guarded_page(browser, server, width, height)
    try:
        yield page, errors
    finally:
        page.context.close()
    assert not blocked, f"requests left 127.0.0.1: {blocked}"
    errors.check()


@pytest.fixture
def page_and_errors(browser: Browser, server: str) -> Iterator[tuple[Page, PageErrors]]:
    yield from _checked_page(browser, server, 1280, 800)


@pytest.fixture
def wide_page(browser: Browser, server: str) -> Iterator[tuple[Page, PageErrors]]:
    yield from _checked_page(browser, server, 1920, 1080)


def pytest_sessionstart(session: pytest.Session) -> None:
    if SCREENSHOTS.exists():
        shutil.rmtree(SCREENSHOTS, ignore_errors=True)


@pytest.fixture
def phone_page(browser: Browser, server: str) -> Iterator[tuple[Page, PageErrors]]:
    yield from _checked_page(browser, server, 390, 844)
