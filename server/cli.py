"""The ``enginebench`` console script: ``serve`` the dashboard or ``run`` one config headless."""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from engine_core import ConfigError


def _summary_text(outcome: Any, elapsed_s: float) -> str:
    lines = [f"status: {outcome.status}" + (f" ({outcome.reason})" if outcome.reason else "")]
    lines += [
        f"  {k}: {v:.6g}" if isinstance(v, float) else f"  {k}: {len(v)} (see --json)" if isinstance(v, list) else f"  {k}: {v}"
        for k, v in outcome.summary.items()
    ]
    if outcome.summary.get("stationary_points"):
        lines.append("  stationary points (mean ± std over the record window):")
        lines.append(
            f"  {'step':>4}  {'label':<12} {'window [s]':>15}  {'speed [rpm]':>16}  {'engine torque [Nm]':>20}  {'dyno torque [Nm]':>18}"
        )
        for p in outcome.summary["stationary_points"]:
            m, s = p["mean"], p["std"]
            lines.append(
                f"  {p['step']:>4}  {p['label']:<12} {p['t0_s']:7.3f}-{p['t1_s']:7.3f}  {m['speed_rpm']:8.2f} ± {s['speed_rpm']:5.2f}"
                f"  {m['engine_torque_nm']:10.3f} ± {s['engine_torque_nm']:6.3f}  {m['dyno_torque_nm']:9.3f} ± {s['dyno_torque_nm']:5.3f}"
            )
    lines += [f"  event at {e['time_s']:.3f} s: {e['kind']}" for e in outcome.events[:20]]
    lines.append(f"elapsed: {elapsed_s:.3f} s")
    return "\n".join(lines)


def write_csv(path: Path, channels: dict[str, np.ndarray], units: dict[str, str]) -> None:
    """Wide CSV: one row per sample, one column per channel, units in the header."""
    names = list(channels)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")  # the rows' line ending (np.savetxt), as the REST export
        w.writerow([f"{n} [{units.get(n, '-')}]" for n in names])
        # 9 significant digits, as the REST export writes them (every stored float32 exactly)
        np.savetxt(fh, np.column_stack([channels[n] for n in names]), delimiter=",", fmt="%.9g")


def cmd_run(args: argparse.Namespace) -> int:
    from engine_core import execute, parse_run_config

    try:
        doc = json.loads(Path(args.config).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        print(f"error: cannot read {args.config}: {exc}", file=sys.stderr)
        return 2
    try:
        config = parse_run_config(doc, max_duration_s=args.max_duration_s)
    except ConfigError as exc:
        print(f"error: invalid config: {exc}", file=sys.stderr)
        return 2
    if config.kind == "live":
        print("error: kind: 'live' sessions are interactive; start them from the dashboard or REST API", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    outcome = execute(config)
    elapsed = time.perf_counter() - t0
    if args.out and outcome.channels:
        write_csv(Path(args.out), outcome.channels, outcome.units)
    elif args.out:
        print(f"note: the run produced no signals; {args.out} was not written", file=sys.stderr)
    if args.json:
        doc_out = dict(outcome.summary)
        doc_out.update(status=outcome.status, reason=outcome.reason, events=outcome.events, elapsed_s=elapsed)
        print(json.dumps(doc_out, indent=2, default=float))
    elif config.kind == "paper" and outcome.status == "succeeded":
        from engine_core import paper_table_text

        print(paper_table_text(outcome.summary))
        print(f"status: {outcome.status}" + (f" ({outcome.reason})" if outcome.reason else ""))
    else:
        print(_summary_text(outcome, elapsed))
    return 0 if outcome.status in ("succeeded", "tripped") else 1


class PortInUse(RuntimeError):
    """Another process listens on the port ``serve`` was given."""


def _check_port_free(host: str, port: int) -> None:
    """Raise :class:`PortInUse` naming the port when another process listens on ``host:port``."""
    import socket

    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as uvicorn binds
        try:
            s.bind((host, port))
        except OSError as exc:
            raise PortInUse(f"port {port} on {host} is in use ({exc.strerror}); choose another with --port") from None


def cmd_serve(args: argparse.Namespace) -> int:
    from server.app import run
    from server.settings import Settings

    overrides: dict[str, Any] = {"host": args.host, "port": args.port}
    if args.data_dir:
        overrides["data_dir"] = args.data_dir
    if args.database_url:
        overrides["database_url"] = args.database_url
    from server.app import CannotStart, check_can_start
    from server.datalock import DataDirLock, DataDirLocked
    from server.db import Database
    from server.migrate import SchemaTooNew
    from server.users import Identity

    settings = Settings(**{k: v for k, v in overrides.items() if v is not None})
    try:
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        # clear messages before uvicorn, which would print a traceback for these a few seconds in
        if not settings.database_url:  # SQLite: one server per data directory
            probe = DataDirLock(settings.data_dir)
            probe.acquire()
            probe.release()
        _check_port_free(settings.host, settings.port)
        check_can_start(settings, Identity(Database(settings.resolved_database_url)))
        run(settings)
    except (CannotStart, DataDirLocked, SchemaTooNew, PortInUse) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. a data directory that cannot be created or written
        where = f" ({exc.filename})" if exc.filename else ""
        print(f"error: {exc.strerror or exc}{where}; choose a writable --data-dir", file=sys.stderr)
        return 2
    return 0


def _identity(args: argparse.Namespace) -> Any:
    """The data directory's accounts (the same database the server uses; the server need not run)."""
    from server.db import Database
    from server.settings import Settings
    from server.users import Identity

    settings = Settings(**({"data_dir": args.data_dir} if args.data_dir else {}))
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    return Identity(Database(settings.resolved_database_url))


def _read_password(args: argparse.Namespace) -> str:
    import getpass

    if args.password_stdin:
        return sys.stdin.readline().rstrip("\n")
    first = getpass.getpass(f"password for {args.username}: ")
    if getpass.getpass("again: ") != first:
        raise SystemExit("error: the passwords differ")
    return first


def cmd_users(args: argparse.Namespace) -> int:
    from server import audit
    from server.errors import ApiError

    identity = _identity(args)
    try:
        if args.action == "add":
            info = identity.add_user(args.username, _read_password(args), args.role)
            print(f"added {info.username} ({info.role})")
        elif args.action == "list":
            for u in identity.list_users():
                print(f"{u.username}\t{u.role}\t{u.created_at:%Y-%m-%d %H:%M}")
            return 0
        elif args.action == "remove":
            identity.remove_user(args.username)
            print(f"removed {args.username}")
        elif args.action == "set-role":
            info = identity.set_role(args.username, args.role)
            print(f"{info.username} is now {info.role}")
        elif args.action == "passwd":
            ended, revoked = identity.reset_password(args.username, _read_password(args))
            print(f"password of {args.username} set; {ended} session(s) ended, {revoked} API token(s) revoked")
    except ApiError as exc:
        print(f"error: {exc.message}", file=sys.stderr)
        return 2
    audit.record_named(
        identity.db,
        "cli",
        "admin",
        "local",
        "cli",
        "user.reset_password" if args.action == "passwd" else f"user.{args.action.replace('-', '_')}",
        args.username,
        **({"role": args.role} if getattr(args, "role", None) else {}),
    )
    return 0


def cmd_tokens(args: argparse.Namespace) -> int:
    from server import audit
    from server.errors import ApiError
    from server.principal import Principal

    identity = _identity(args)
    try:
        if args.action == "create":
            user = next((u for u in identity.list_users() if u.username == args.username), None)
            if user is None:
                print(f"error: no user {args.username!r}", file=sys.stderr)
                return 2
            info, secret = identity.create_token(Principal(user.username, user.role, "session"), args.name, args.role)
            audit.record_named(identity.db, "cli", "admin", "local", "cli", "token.create", info.id, owner=user.username)
            print(f"token {info.id} for {info.username} ({info.role}); shown once, store it now:\n{secret}")
        elif args.action == "list":
            for t in identity.list_tokens(args.username):
                state = f"revoked {t.revoked_at:%Y-%m-%d %H:%M}" if t.revoked_at else "active"
                print(f"{t.id}\t{t.username}\t{t.role}\t{t.name}\t{state}")
        elif args.action == "revoke":
            identity.revoke_token(args.token_id, Principal("cli", "admin", "local"))
            audit.record_named(identity.db, "cli", "admin", "local", "cli", "token.revoke", args.token_id)
            print(f"revoked {args.token_id}")
    except ApiError as exc:
        print(f"error: {exc.message}", file=sys.stderr)
        return 2
    return 0


def _add_identity_parsers(sub: Any) -> None:
    roles = ["viewer", "engineer", "operator", "admin"]
    u = sub.add_parser("users", help="accounts: add, list, remove, set-role, passwd (on the data directory's database)")
    u.set_defaults(func=cmd_users)
    us = u.add_subparsers(dest="action", required=True)
    for name in ("add", "list", "remove", "set-role", "passwd"):
        a = us.add_parser(name)
        a.add_argument("--data-dir", default=None, help="data directory (default ./enginebench-data)")
        if name != "list":
            a.add_argument("username")
        if name in ("add", "set-role"):
            a.add_argument("--role", choices=roles, required=True)
        if name in ("add", "passwd"):
            a.add_argument("--password-stdin", action="store_true", help="read the password from stdin (scripts)")
    t = sub.add_parser("tokens", help="personal API tokens: create, list, revoke")
    t.set_defaults(func=cmd_tokens)
    ts = t.add_subparsers(dest="action", required=True)
    c = ts.add_parser("create")
    c.add_argument("username")
    c.add_argument("--name", default="", help="what the token is for")
    c.add_argument("--role", choices=roles, default=None, help="at most the owner's role (default: the owner's)")
    ls = ts.add_parser("list")
    ls.add_argument("username", nargs="?", default=None)
    r = ts.add_parser("revoke")
    r.add_argument("token_id")
    for p in (c, ls, r):
        p.add_argument("--data-dir", default=None, help="data directory (default ./enginebench-data)")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="enginebench", description="Virtual engine / DC-dynamometer test bench.")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("serve", help="start the dashboard and REST API (uvicorn, SQLite under the data directory)")
    s.add_argument("--host", default=None, help="bind address (default 127.0.0.1)")
    s.add_argument("--port", type=int, default=None, help="port (default 8000)")
    s.add_argument("--data-dir", default=None, help="data directory holding the SQLite file and signals")
    s.add_argument(
        "--database-url",
        default=None,
        help="SQLAlchemy URL of the run history, e.g. postgresql+psycopg://user@host:5432/enginebench "
        "(default: SQLite file in the data directory)",
    )
    s.set_defaults(func=cmd_serve)
    r = sub.add_parser("run", help="run one run-config JSON file headless and print its summary")
    r.add_argument("config", help="path of a run config JSON document")
    r.add_argument("--json", action="store_true", help="print the summary as one JSON document")
    r.add_argument("--out", default=None, help="write the full-resolution signals to this CSV file")
    r.add_argument("--max-duration-s", type=float, default=3600.0, help="longest run accepted [s]")
    r.set_defaults(func=cmd_run)
    _add_identity_parsers(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``enginebench`` script."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except BrokenPipeError:  # ``enginebench run ... | head``: the reader left; not an error of ours
        sys.stderr.close()
        return 0
    except ValidationError as exc:
        if exc.title != "Settings":
            raise
        # a bad ENGINEBENCH_* variable or flag: name it and what is wrong, without a traceback
        for err in exc.errors():
            name = ".".join(str(p) for p in err["loc"])
            print(f"error: setting {name} (ENGINEBENCH_{name.upper()}): {err['msg']}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
