"""The ``uamcas`` command. Sub-commands live beside the code they drive (``uamcas_mav/tools``)."""

from __future__ import annotations

import argparse
import sys

from sim_vehicles import cli as sitl_cli
from uamcas_mav import __version__
from uamcas_mav.daemon import cli as daemon_cli
from uamcas_mav.errors import UamcasError
from uamcas_mav.tools import campaign, decide, demo, doctor, emit, health, plot, run


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="uamcas", description="UAM-CAS collision avoidance for eVTOL air taxis")
    parser.add_argument("--version", action="version", version=f"uamcas {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    decide.add_parser(sub)
    sitl_cli.add_parser(sub)
    daemon_cli.add_parser(sub)
    emit.add_parser(sub)
    run.add_parser(sub)
    demo.add_parser(sub)
    campaign.add_parser(sub)
    doctor.add_parser(sub)
    plot.add_parser(sub)
    health.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except UamcasError as exc:
        print(f"uamcas: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
