"""The ``uamcas`` command. Sub-commands live beside the code they drive (``uamcas_mav/tools``).

Only the sub-command asked for is imported: every process the tools start (a daemon, a SITL, an
emitter) would otherwise pay for matplotlib and the simulator, about a second of CPU each."""

from __future__ import annotations

import argparse
import importlib
import sys

from uamcas_mav import __version__
from uamcas_mav.errors import UamcasError

#: sub-command: the module whose ``add_parser`` defines it, in the order ``uamcas --help`` lists them
COMMANDS = {
    "decide": "uamcas_mav.runner.decide",
    "sitl": "sim_vehicles.cli",
    "daemon": "uamcas_mav.daemon.cli",
    "emit": "uamcas_mav.peers.emit",
    "run": "uamcas_mav.runner.run",
    "demo": "uamcas_mav.runner.demo",
    "campaign": "uamcas_mav.campaign.cli",
    "doctor": "uamcas_mav.ops.doctor",
    "plot": "uamcas_mav.ops.plot",
    "health": "uamcas_mav.ops.health",
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """Every sub-command, or ``only`` that one (what ``main`` builds for a command line naming it)."""
    parser = argparse.ArgumentParser(prog="uamcas", description="UAM-CAS collision avoidance for eVTOL air taxis")
    parser.add_argument("--version", action="version", version=f"uamcas {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, module in COMMANDS.items():
        if only is None or name == only:
            importlib.import_module(module).add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    command_line = argv is None  # this process's own command (not a caller's, in process)
    argv = sys.argv[1:] if argv is None else argv
    only = argv[0] if argv and argv[0] in COMMANDS else None
    if command_line and only == "daemon":
        from uamcas_mav.daemon.hugepages import restart_on_huge_pages

        restart_on_huge_pages()  # before the imports: the interpreter starts again, on huge pages
    args = build_parser(only).parse_args(argv)
    try:
        return int(args.func(args))
    except UamcasError as exc:
        print(f"uamcas: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
