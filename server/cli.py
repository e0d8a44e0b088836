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

from engine_core.errors import ConfigError


def _summary_text(outcome: Any, elapsed_s: float) -> str:
    lines = [f"status: {outcome.status}" + (f" ({outcome.reason})" if outcome.reason else "")]
    lines += [f"  {k}: {v:.6g}" if isinstance(v, float) else f"  {k}: {v}" for k, v in outcome.summary.items()]
    lines += [f"  event at {e['time_s']:.3f} s: {e['kind']}" for e in outcome.events[:20]]
    lines.append(f"elapsed: {elapsed_s:.3f} s")
    return "\n".join(lines)


def write_csv(path: Path, channels: dict[str, np.ndarray], units: dict[str, str]) -> None:
    """Wide CSV: one row per sample, one column per channel, units in the header."""
    names = list(channels)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([f"{n} [{units.get(n, '-')}]" for n in names])
        w.writerows(np.column_stack([channels[n] for n in names]).tolist())


def cmd_run(args: argparse.Namespace) -> int:
    from engine_core.config import parse_run_config
    from engine_core.runs import execute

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
        from engine_core.studies import paper_table_text

        print(paper_table_text(outcome.summary))
    else:
        print(_summary_text(outcome, elapsed))
    return 0 if outcome.status in ("succeeded", "tripped") else 1


def cmd_serve(args: argparse.Namespace) -> int:
    from server.app import run
    from server.settings import Settings

    overrides: dict[str, Any] = {"host": args.host, "port": args.port}
    if args.data_dir:
        overrides["data_dir"] = args.data_dir
    run(Settings(**{k: v for k, v in overrides.items() if v is not None}))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="enginebench", description="Virtual engine / DC-dynamometer test bench.")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("serve", help="start the dashboard and REST API (uvicorn, SQLite under the data directory)")
    s.add_argument("--host", default=None, help="bind address (default 127.0.0.1)")
    s.add_argument("--port", type=int, default=None, help="port (default 8000)")
    s.add_argument("--data-dir", default=None, help="data directory holding the SQLite file and signals")
    s.set_defaults(func=cmd_serve)
    r = sub.add_parser("run", help="run one run-config JSON file headless and print its summary")
    r.add_argument("config", help="path of a run config JSON document")
    r.add_argument("--json", action="store_true", help="print the summary as one JSON document")
    r.add_argument("--out", default=None, help="write the full-resolution signals to this CSV file")
    r.add_argument("--max-duration-s", type=float, default=3600.0, help="longest run accepted [s]")
    r.set_defaults(func=cmd_run)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``enginebench`` script."""
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
