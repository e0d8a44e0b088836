"""Per-user quotas: queued or running runs, live sessions, stored bytes (429 with ``Retry-After``).

Each check counts what the user has now in the database and refuses the request that would go
over (``TooManyRequests``, naming the setting).  Stored bytes are the user's run signal files plus
their dataset files; soft-deleted ones do not count (they leave with the retention purge, which
is the admin's choice, not the user's).  A check admits a request while the user is still under
the quota, so one run or upload may carry the total past it; the next one is refused.  With
authentication off (the implicit local user of a loopback server) there are no quotas.

A check before the request runs is only a fast refusal: parallel requests all pass it before any
of them has stored its run.  The run quotas are therefore checked again by :func:`admit_run`
inside the write transaction that inserts the run, and the stored-bytes quota by
:func:`admit_stored_bytes` inside the one that inserts a dataset, each after taking a per-user
lock that lives in the database (so it holds across PostgreSQL replicas, not only threads): a
transaction-scoped advisory lock on PostgreSQL, the database write lock on SQLite.  The count and
the insert are then one step: of 8 parallel live-session requests against a quota of 2, exactly 2
are admitted, and of 8 parallel uploads exactly those that find the user still under the quota.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from sqlalchemy import func, text
from sqlmodel import Session, col, select

from server.db import ACTIVE_STATUSES, Database, DatasetRow, RunRow
from server.errors import TooManyRequests
from server.settings import Settings


def _count_in(session: Session, username: str, *, live_only: bool) -> int:
    conds: list[Any] = [RunRow.created_by == username, col(RunRow.status).in_(ACTIVE_STATUSES)]
    if live_only:
        conds.append(RunRow.kind == "live")
    return int(session.exec(select(func.count()).select_from(RunRow).where(*conds)).one())


def _count_runs(db: Database, username: str, *, live_only: bool) -> int:
    with db.read() as s:
        return _count_in(s, username, live_only=live_only)


#: First key of the PostgreSQL advisory locks of the quotas (the second is the user name's hash).
QUOTA_LOCK_NAMESPACE = 0x45425154  # "EBQT"


def lock_user_quota(session: Session, username: str) -> None:
    """Take, in ``session``'s transaction, the lock that serialises ``username``'s quota checks.

    PostgreSQL: ``pg_advisory_xact_lock`` on (namespace, hash of the name), released at commit or
    rollback, seen by every replica.  SQLite: a write statement, which takes the database's write
    lock for the rest of the transaction (it matches no row: ``rowid`` is never negative), so no
    other connection, thread or process, can insert between this count and this insert.
    """
    if session.get_bind().dialect.name == "postgresql":
        session.execute(
            text("SELECT pg_advisory_xact_lock(:ns, hashtext(:username))"),
            {"ns": QUOTA_LOCK_NAMESPACE, "username": username},
        )
    else:
        session.execute(text("UPDATE runs SET status = status WHERE rowid < 0"))


_STATUS_PARAMS = {f"status{i}": status for i, status in enumerate(ACTIVE_STATUSES)}
#: Both counts of :func:`admit_run` in one statement (a plain statement: the ORM select costs ~3 ms more each,
#: and this one runs under the write lock).
_COUNTS = text(
    "SELECT count(*), coalesce(sum(CASE WHEN kind = 'live' THEN 1 ELSE 0 END), 0) FROM runs "
    f"WHERE created_by = :username AND status IN ({', '.join(':' + k for k in _STATUS_PARAMS)})"
)


def admit_run(session: Session, settings: Settings, username: str, *, live: bool) -> None:
    """In the transaction that inserts ``username``'s new run: lock, count, and raise the 429 if over.

    Checks ``quota_active_runs`` and, for a live session, ``quota_live_sessions``, counting the
    rows committed before the lock was granted (a READ COMMITTED statement after the lock sees them).
    """
    lock_user_quota(session, username)
    active, live_now = session.execute(_COUNTS, {"username": username, **_STATUS_PARAMS}).one()
    _raise_active(settings, username, int(active))
    if live:
        _raise_live(settings, username, int(live_now))


def _stored_in(session: Session, username: str, *, deleted_only: bool = False) -> int:
    run_rows = RunRow.created_by == username
    dataset_rows = DatasetRow.created_by == username
    if deleted_only:
        run_rows = run_rows & RunRow.deleted_at.is_not(None)  # type: ignore[union-attr]
        dataset_rows = dataset_rows & DatasetRow.deleted_at.is_not(None)  # type: ignore[union-attr]
    runs = session.exec(select(func.coalesce(func.sum(RunRow.signals_bytes), 0)).where(run_rows)).one()
    datasets = session.exec(select(func.coalesce(func.sum(DatasetRow.stored_bytes), 0)).where(dataset_rows)).one()
    return int(runs) + int(datasets)


def stored_bytes(db: Database, username: str) -> int:
    """Bytes of the user's run signal files and dataset files on disk.

    Soft-deleted ones count until they are purged: their files stay for the retention period,
    so deleting and uploading again cannot fill the disk past the quota.
    """
    with db.read() as s:
        return _stored_in(s, username)


def admit_stored_bytes(session: Session, settings: Settings, username: str) -> None:
    """In the transaction that inserts ``username``'s new dataset: lock, sum, and raise the 429 if over.

    The sum counts the rows committed before the lock was granted, so parallel uploads are
    admitted one at a time, each seeing the bytes of those admitted before it.
    """
    lock_user_quota(session, username)
    _raise_stored(settings, username, _stored_in(session, username), lambda: _stored_in(session, username, deleted_only=True))


def check_active_runs(db: Database, settings: Settings, username: str) -> None:
    """429 when ``username`` already has ``quota_active_runs`` queued or running runs."""
    _raise_active(settings, username, _count_runs(db, username, live_only=False))


def _raise_active(settings: Settings, username: str, active: int) -> None:
    if active >= settings.quota_active_runs:
        raise TooManyRequests(
            f"{username} has {active} queued or running runs, the quota is "
            f"{settings.quota_active_runs} (quota_active_runs); wait for one to finish",
            field="quota_active_runs",
            retry_after_s=settings.retry_after_s,
        )


def check_live_sessions(db: Database, settings: Settings, username: str) -> None:
    """429 when ``username`` already runs ``quota_live_sessions`` live sessions."""
    _raise_live(settings, username, _count_runs(db, username, live_only=True))


def _raise_live(settings: Settings, username: str, live: int) -> None:
    if live >= settings.quota_live_sessions:
        raise TooManyRequests(
            f"{username} has {live} live sessions running, the quota is "
            f"{settings.quota_live_sessions} (quota_live_sessions); stop one first",
            field="quota_live_sessions",
            retry_after_s=settings.retry_after_s,
        )


def check_stored_bytes(db: Database, settings: Settings, username: str) -> None:
    """429 when ``username``'s stored bytes have reached ``quota_stored_bytes``."""

    def deleted() -> int:
        with db.read() as s:
            return _stored_in(s, username, deleted_only=True)

    _raise_stored(settings, username, stored_bytes(db, username), deleted)


def _raise_stored(settings: Settings, username: str, used: int, deleted: Callable[[], int]) -> None:
    if used >= settings.quota_stored_bytes:
        # deleted ones count until purged: their files stay for the retention period, or until an admin purges them
        raise TooManyRequests(
            f"{username} stores {used} bytes of runs and datasets ({deleted()} of them deleted, kept until the "
            f"retention period ends or an admin purges them), the quota is {settings.quota_stored_bytes} "
            "(quota_stored_bytes); delete runs or datasets and ask an admin to purge them",
            field="quota_stored_bytes",
            retry_after_s=settings.retry_after_s,
        )
