"""Browser flows with authentication on: log in, what a viewer sees, a lease takeover seen by its holder, the audit page."""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from playwright.sync_api import Browser, Page, expect

from server.db import Database
from server.settings import Settings
from server.testing import start_server, stop_server
from server.users import Identity
from tests.web.conftest import PageErrors, _guarded_page
from tests.web.test_pages import assert_header_fits

PASSWORD = "correct-horse-42"
TIMEOUT_MS = 45_000  # a wait, not a timing: a loaded 2-core machine (load 25 in one CI run) needed more than 20 s to load a page
USERS = {"admin1": "admin", "viewer1": "viewer", "op1": "operator", "op2": "operator"}


@pytest.fixture(scope="module")
def auth_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    data = tmp_path_factory.mktemp("web-auth")
    identity = Identity(Database(Settings(data_dir=data).resolved_database_url))
    for name, role in USERS.items():
        identity.add_user(name, PASSWORD, role)
    identity.db.dispose()
    proc, base = start_server(
        data,
        env={
            "ENGINEBENCH_AUTH": "on",
            "ENGINEBENCH_WARM_UP": "false",
            "ENGINEBENCH_LIVE_LEASE_S": "6",
            "ENGINEBENCH_MAX_WORKERS": "1",
        },
        wait_for_workers=False,
    )
    try:
        yield base
    finally:
        stop_server(proc)


@pytest.fixture
def pages(browser: Browser, auth_server: str) -> Iterator[list[tuple[Page, PageErrors]]]:
    """Up to two independent browser contexts (two people), checked for console errors afterwards."""
    made: list[tuple[Page, PageErrors, list[str]]] = []
    out: list[tuple[Page, PageErrors]] = []
    for _ in range(2):
        page, errors, blocked = _guarded_page(browser, auth_server, 1280, 800, bypass_csp=False)  # the real CSP
        made.append((page, errors, blocked))
        out.append((page, errors))
    try:
        yield out
    finally:
        for page, _, _ in made:
            page.context.close()
    for _, errors, blocked in made:
        assert not blocked
        # a failed login (401) and a refused lease before the takeover (409) are expected; Chromium logs them
        errors[:] = [e for e in errors if not ("Failed to load resource" in e and ("status of 401" in e or "status of 409" in e))]
        errors.check()


def log_in(page: Page, username: str) -> None:
    page.goto("/#/bench")
    expect(page.locator("#login-form")).to_be_visible(timeout=TIMEOUT_MS)
    page.fill("#login-username", username)
    page.fill("#login-password", PASSWORD)
    page.click("#login-submit")
    expect(page.locator("#user-name")).to_have_text(username, timeout=TIMEOUT_MS)


def wait_js(page: Page, expression: str, timeout_s: float = TIMEOUT_MS / 1000) -> None:
    """Poll ``expression`` with page.evaluate (CDP, not eval: wait_for_function would need 'unsafe-eval')."""
    deadline = time.monotonic() + timeout_s
    while not page.evaluate(expression):
        assert time.monotonic() < deadline, f"timed out waiting for {expression}"
        time.sleep(0.1)


def shot(page: Page, screenshots: Path, name: str) -> None:
    page.screenshot(path=str(screenshots / f"auth-{name}.png"), full_page=False)


def test_log_in_wrong_password_then_right_and_log_out(pages, screenshots) -> None:  # type: ignore[no-untyped-def]
    page = pages[0][0]
    page.goto("/#/history")
    expect(page.locator("#login-form")).to_be_visible(timeout=TIMEOUT_MS)
    page.fill("#login-username", "op1")
    page.fill("#login-password", "not-the-password")
    page.click("#login-submit")
    expect(page.locator("#login-msg")).to_contain_text("Wrong user name or password")
    shot(page, screenshots, "login-error")
    page.fill("#login-password", PASSWORD)
    page.click("#login-submit")
    expect(page.locator("#user-role")).to_have_text("operator", timeout=TIMEOUT_MS)
    assert page.url.endswith("#/history")  # back where the login interrupted
    expect(page.locator("#nav-audit")).to_be_hidden()
    page.click("#logout")
    expect(page.locator("#login-form")).to_be_visible()


def test_a_viewer_cannot_see_the_console_controls(pages, screenshots) -> None:  # type: ignore[no-untyped-def]
    viewer, operator = pages[0][0], pages[1][0]
    log_in(viewer, "viewer1")
    viewer.goto("/#/bench")
    wait_js(viewer, "window.stats && window.stats.chartsReady")
    expect(viewer.locator("#estop")).to_be_hidden()
    expect(viewer.locator("#live-start")).to_be_hidden()
    expect(viewer.locator("#throttle-slider")).to_be_hidden()
    shot(viewer, screenshots, "viewer-console")
    log_in(operator, "op1")
    operator.goto("/#/bench")
    wait_js(operator, "window.stats && window.stats.chartsReady")
    expect(operator.locator("#live-start")).to_be_visible()


def test_an_operator_takes_the_lease_and_the_holder_sees_a_second_operators_takeover(pages, screenshots) -> None:  # type: ignore[no-untyped-def]
    first, second = pages[0][0], pages[1][0]
    log_in(first, "op1")
    first.goto("/#/bench")
    wait_js(first, "window.stats && window.stats.chartsReady")
    first.click("#live-start")
    wait_js(first, "window.stats.frames >= 3")
    log_in(second, "op2")
    second.goto("/#/bench")
    take = second.locator("#other-sessions button", has_text="Take control")
    expect(take.first).to_be_visible(timeout=TIMEOUT_MS)
    take.first.click()
    expect(second.locator("#other-sessions")).to_contain_text("p1 holds the control lease")
    second.locator("#other-sessions .take-over").first.click()
    wait_js(second, "window.stats.frames >= 3")
    # the holder is told at once (stream event) and again by its next lease renewal
    expect(first.locator("#session-msg")).to_contain_text(
        re.compile("op2 took over control from op1|taken over by op2"), timeout=TIMEOUT_MS
    )
    shot(first, screenshots, "takeover-seen-by-holder")
    shot(second, screenshots, "takeover-new-holder")
    # the new holder's e-stop puts the bench in its safe state; ending the session frees the console
    second.click("#estop")
    expect(second.locator("#safe-panel")).to_contain_text("EMERGENCY STOP", timeout=TIMEOUT_MS)
    second.click("#live-stop")
    # the session ends once its 10 s coast-down tail (bench time, paced at real time) is recorded and stored
    expect(second.locator("#live-start")).to_be_enabled(timeout=60_000)


def test_the_audit_page_filters_and_exports(pages, screenshots) -> None:  # type: ignore[no-untyped-def]
    page = pages[0][0]
    log_in(page, "admin1")
    expect(page.locator("#nav-audit")).to_be_visible()
    page.click("#nav-audit")
    expect(page.locator("#audit-total")).to_be_visible(timeout=TIMEOUT_MS)
    expect(page.locator(".audit-table")).to_contain_text("auth.login")
    page.fill("#audit-action", "live.")
    page.click("#audit-apply")
    # the unfiltered table holds live.lease rows too: wait for the filtered answer itself (every row a live. action)
    wait_js(
        page,
        "(() => { const c = [...document.querySelectorAll('.audit-table tbody tr td:nth-child(6)')];"
        " return c.length > 0 && c.every((td) => td.textContent.startsWith('live.')); })()",
    )
    actions = page.locator(".audit-table tbody tr td:nth-child(6)").all_inner_texts()
    assert actions and all(a.startswith("live.") for a in actions)
    assert "action=live." in (page.locator("#audit-csv").get_attribute("href") or "")
    with page.expect_download() as dl:
        page.click("#audit-csv")
    text = Path(dl.value.path()).read_text()
    assert text.splitlines()[0].startswith("id,at,actor") and "live.lease" in text and "auth.login," not in text
    shot(page, screenshots, "audit-page")


def test_every_page_works_under_the_csp(pages, screenshots) -> None:  # type: ignore[no-untyped-def]
    """The dashboard with the real CSP: every page renders, no CSP violation or other console error (checked by the fixture)."""
    page = pages[0][0]
    log_in(page, "admin1")
    # the widest header (an admin's nav, the user's name, role and Log out, the version) keeps to one line at 1280;
    # the version is read at page load (it is not filled in after a login on the same page load)
    page.reload()
    wait_js(page, "document.getElementById('server-version').textContent !== '' && document.getElementById('user-name')")
    assert_header_fits(page, 1280)
    for route, ready in (
        ("bench", "window.stats && window.stats.chartsReady"),
        ("history", "window.historyView && window.historyView.loaded"),
        ("identify", "window.kindView && window.kindView.page === 'identify'"),
        ("cruise", "window.kindView && window.kindView.page === 'cruise'"),
        ("paper", "window.kindView && window.kindView.page === 'paper'"),
        ("audit", "document.querySelector('#audit-total')"),
    ):
        page.goto(f"/#/{route}")
        wait_js(page, ready)
    wait_js(page, "document.querySelectorAll('.js-plotly-plot').length >= 0")
    shot(page, screenshots, "csp-audit")


def test_api_tokens_are_created_shown_once_used_and_revoked_in_the_ui(pages, auth_server, screenshots) -> None:  # type: ignore[no-untyped-def]
    import httpx

    page = pages[0][0]
    log_in(page, "op1")
    page.click("#user-name")
    expect(page.locator("#token-create")).to_be_visible(timeout=TIMEOUT_MS)
    assert page.locator("#token-role option").all_inner_texts() == ["viewer", "engineer", "operator"]  # never above op1
    page.fill("#token-name", "nightly")
    page.select_option("#token-role", "viewer")
    page.click("#token-create")
    token = page.locator("#token-value").inner_text()
    assert token.startswith("ebt_")
    expect(page.locator(".token-table")).to_contain_text("nightly")
    shot(page, screenshots, "tokens")
    auth = {"Authorization": f"Bearer {token}"}
    assert httpx.get(f"{auth_server}/api/runs", headers=auth).status_code == 200
    assert httpx.post(f"{auth_server}/api/runs", headers=auth, json={"kind": "bench"}).status_code == 403  # viewer token
    page.locator(".token-table button", has_text="Revoke").first.click()
    expect(page.locator(".token-table")).to_contain_text("revoked", timeout=TIMEOUT_MS)
    assert httpx.get(f"{auth_server}/api/runs", headers=auth).status_code == 401


def test_an_admin_manages_users_and_a_user_changes_their_own_password(pages, auth_server, screenshots) -> None:  # type: ignore[no-untyped-def]
    import httpx

    def can_log_in(username: str, password: str) -> bool:
        r = httpx.post(f"{auth_server}/api/auth/login", json={"username": username, "password": password})
        return r.status_code == 200

    admin, person = pages[0][0], pages[1][0]
    log_in(admin, "admin1")
    expect(admin.locator("#nav-users")).to_be_visible()
    admin.click("#nav-users")
    expect(admin.locator(".user-table")).to_contain_text("viewer1", timeout=TIMEOUT_MS)
    # add
    admin.fill("#user-new-name", "newhire")
    admin.fill("#user-new-password", "initial-password-1")
    admin.select_option("#user-new-role", "engineer")
    admin.click("#user-add")
    row = admin.locator(".user-table tr", has_text="newhire")
    expect(row).to_be_visible(timeout=TIMEOUT_MS)
    assert admin.locator("#role-newhire").input_value() == "engineer"
    # set role
    admin.select_option("#role-newhire", "operator")
    expect(admin.locator("#toast")).to_contain_text("newhire is now operator", timeout=TIMEOUT_MS)
    me = httpx.post(f"{auth_server}/api/auth/login", json={"username": "newhire", "password": "initial-password-1"})
    assert me.status_code == 200 and me.json()["role"] == "operator"
    # reset password
    row.locator("button[data-action=reset]").click()
    admin.fill("#reset-newhire", "reset-password-22")
    admin.locator("form.inline-reset button").click()
    expect(row.locator("button[data-action=reset]")).to_be_visible(timeout=TIMEOUT_MS)
    assert can_log_in("newhire", "reset-password-22") and not can_log_in("newhire", "initial-password-1")
    shot(admin, screenshots, "users-page")
    # the user changes their own password on the account page
    person.goto("/#/bench")
    expect(person.locator("#login-form")).to_be_visible(timeout=TIMEOUT_MS)
    person.fill("#login-username", "newhire")
    person.fill("#login-password", "reset-password-22")
    person.click("#login-submit")
    expect(person.locator("#user-name")).to_have_text("newhire", timeout=TIMEOUT_MS)
    person.click("#user-name")
    expect(person.locator("#pw-save")).to_be_visible(timeout=TIMEOUT_MS)
    person.fill("#pw-current", "reset-password-22")
    person.fill("#pw-new", "chosen-by-me-333")
    person.fill("#pw-again", "chosen-by-me-333")
    person.click("#pw-save")
    expect(person.locator("#toast")).to_contain_text("Password changed", timeout=TIMEOUT_MS)
    shot(person, screenshots, "account-password")
    assert can_log_in("newhire", "chosen-by-me-333") and not can_log_in("newhire", "reset-password-22")
    # remove
    admin.once("dialog", lambda d: d.accept())
    row.locator("button[data-action=remove]").click()
    expect(admin.locator(".user-table")).not_to_contain_text("newhire", timeout=TIMEOUT_MS)
    assert not can_log_in("newhire", "chosen-by-me-333")


def test_an_admin_restores_a_deleted_dataset_on_the_audit_page(pages, auth_server, screenshots) -> None:  # type: ignore[no-untyped-def]
    import httpx

    with httpx.Client(base_url=auth_server, timeout=30) as op:
        csrf = op.post("/api/auth/login", json={"username": "op1", "password": PASSWORD}).json()["csrf_token"]
        body = b"time_s,throttle_deg,engine_torque_nm\n" + b"".join(f"{k * 0.01:.2f},5,60\n".encode() for k in range(50))
        r = op.post("/api/datasets", files={"file": ("kept.csv", body, "text/csv")}, headers={"X-CSRF-Token": csrf})
        assert r.status_code == 201, r.text
        did = r.json()["id"]
        assert op.delete(f"/api/datasets/{did}", headers={"X-CSRF-Token": csrf}).status_code == 204
        assert op.get(f"/api/datasets/{did}").status_code == 404
        page = pages[0][0]
        log_in(page, "admin1")
        page.click("#nav-audit")
        row = page.locator(".deleted-datasets-table tr", has_text="kept")
        expect(row).to_contain_text("by op1", timeout=TIMEOUT_MS)
        shot(page, screenshots, "deleted-datasets")
        row.locator(f"button[data-dataset='{did}']").click()
        expect(page.locator("#deleted-datasets")).to_contain_text("No deleted datasets.", timeout=TIMEOUT_MS)
        assert op.get(f"/api/datasets/{did}").status_code == 200


def test_a_signed_in_engineer_uploads_a_dataset_from_the_page(pages, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """With login on, the page's upload carries the session's CSRF token (a direct fetch without it was a 403)."""
    page = pages[0][0]
    log_in(page, "op1")
    page.goto("/#/datasets")
    wait_js(page, "window.datasetsView && window.datasetsView.loaded")
    csv = tmp_path / "bench-log.csv"
    csv.write_text(
        "time_s,throttle_deg,engine_torque_nm\n" + "".join(f"{k / 100},{5 + k % 3},{50 + k % 7}\n" for k in range(200))
    )
    page.set_input_files("#ds-file", str(csv))
    page.click("#ds-upload-btn")
    wait_js(page, "window.datasetsView.selected || document.getElementById('ds-upload-error').textContent !== ''")
    expect(page.locator("#ds-upload-error")).to_have_text("")
    stored = page.evaluate("window.datasetsView.selected")
    assert isinstance(stored, str) and stored, stored
