"""``uamcas campaign``: the validation campaign — every scenario x configuration x CAS on/off (and
each hover time-out), in parallel processes, written to ``--out``: results.csv, results.json,
report.md (the paper's tables beside ours, its findings checked) and PNG figures."""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from uamcas_mav.campaign.plan import SCENARIO_ROOT, find_scenarios, plan_flights
from uamcas_mav.islands import load_islands
from uamcas_mav.islands.configurations import CONFIGURATION_NAMES


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("campaign", help="fly every scenario x configuration x CAS on/off", description=__doc__)
    p.add_argument("--out", type=Path, default=Path("campaign"), help="folder for the results (default ./campaign)")
    p.add_argument("--configs", nargs="+", choices=CONFIGURATION_NAMES, default=list(CONFIGURATION_NAMES))
    p.add_argument(
        "--scenarios", default="*", metavar="GLOB", help="scenario files under scenarios/, e.g. 'airborne/*'"
    )
    p.add_argument("--scenario-root", type=Path, default=SCENARIO_ROOT, help=argparse.SUPPRESS)
    p.add_argument("--mode", choices=("inprocess", "mavlink"), default="inprocess")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="parallel worker processes")
    p.add_argument(
        "--hover-timeout",
        type=float,
        action="append",
        default=None,
        metavar="S",
        help="after S s of hovering, avoid by a heading change instead; repeat for a sweep",
    )
    p.add_argument(
        "--envelope",
        choices=("concentric", "intersecting", "both"),
        default="concentric",
        help="forward-flight envelope shape: the paper's circles, intersecting circles, or both compared",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    # here, not at the top: every `uamcas` command (the daemon too) would pay for matplotlib's import
    from uamcas_mav.campaign.figures import write_figures
    from uamcas_mav.campaign.report import write_report
    from uamcas_mav.campaign.results import write_results
    from uamcas_mav.campaign.runner import fly_all

    started = time.monotonic()
    scenarios = find_scenarios(args.scenario_root, args.scenarios)
    timeouts: tuple[float | None, ...] = (None, *args.hover_timeout) if args.hover_timeout else (None,)
    shapes = ("concentric", "intersecting") if args.envelope == "both" else (args.envelope,)
    flights = plan_flights(scenarios, args.configs, hover_timeouts=timeouts, envelopes=shapes, seed=args.seed)
    rows = fly_all(flights, mode=args.mode, jobs=max(1, args.jobs), progress=not args.no_progress)
    write_results(rows, args.out)
    islands = load_islands()
    figures = write_figures(rows, islands, args.out)
    write_report(rows, islands, args.out, figures)
    print(f"{len(rows)} flights in {time.monotonic() - started:.1f} s -> {args.out}/ (report.md, results.csv, "
          f"results.json, {len(figures)} figures)")  # fmt: skip
    return 0
