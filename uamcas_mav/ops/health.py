"""Status files and ``uamcas health``: a container's health check that means something.

The daemon and the SITL (``--status-file PATH``) rewrite a small JSON file every second of wall time
with what they are doing — the daemon: its link to the autopilot up or not, the autopilot, the
flight phase; the SITL: its sim time. ``uamcas health PATH`` exits 0 only when the file is fresh
(and, with ``--require-link``, the link is up): a hung process, a lost autopilot or a stopped
simulation all turn the check red, where "the process exists" would stay green.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("health", help="exit 0 when a --status-file is fresh (a container health check)")
    p.add_argument("status_file", type=Path)
    p.add_argument("--max-age", type=float, default=5.0, help="seconds since the last rewrite")
    p.add_argument("--require-link", action="store_true", help="also the daemon's autopilot link up")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    try:
        status = json.loads(args.status_file.read_text())
    except (OSError, ValueError) as exc:
        print(f"unhealthy: {args.status_file}: {exc}")
        return 1
    age = time.time() - float(status.get("time", 0.0))
    if age > args.max_age:
        print(f"unhealthy: {args.status_file} is {age:.0f} s old (pid {status.get('pid')})")
        return 1
    if args.require_link and not status.get("link_up"):
        print(f"unhealthy: no autopilot link ({status.get('master', '?')})")
        return 1
    print("healthy: " + ", ".join(f"{k} {v}" for k, v in status.items() if k not in ("time", "pid")))
    return 0
