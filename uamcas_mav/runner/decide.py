"""``uamcas decide``: fly one scenario in process and print the decision sequence.

The quickest way to see what UAM-CAS decides for a configuration: phase changes, manoeuvres
and alerts with their sim times, then the flight's metrics (CPA from ground truth, delays).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from uamcas_mav.islands import load_islands
from uamcas_mav.islands.configurations import CONFIGURATION_NAMES
from uamcas_mav.runner.inprocess import FlightResult, fly
from uamcas_mav.scenario import load_scenario


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("decide", help="fly a scenario in process and print the decision sequence", description=__doc__)
    p.add_argument("scenario", type=Path, help="scenario file (e.g. scenarios/airborne/05_...toml)")
    p.add_argument("--config", choices=CONFIGURATION_NAMES, default="vectored_thrust")
    p.add_argument("--no-cas", action="store_true", help="fly without UAM-CAS (the baseline)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--islands", type=Path, default=None, help="folder with your own island TOML files")
    p.add_argument("--json", type=Path, default=None, help="also write the result as JSON")
    p.set_defaults(func=run)


def _fmt(value: float | None, unit: str, digits: int = 0) -> str:
    return "n/a" if value is None else f"{value:,.{digits}f} {unit}"


def render(result: FlightResult | Mapping[str, Any], description: str) -> str:
    """The decision sequence and the metrics, for a person (``decide``, ``demo``)."""
    r = result.to_json() if isinstance(result, FlightResult) else dict(result)
    lines = [
        f"scenario {r['scenario']}: {description}",
        f"configuration {r['configuration']}, UAM-CAS {'on' if r['cas'] else 'off'}, seed {r['seed']}, "
        f"mode {r['mode']}",
        "",
        f"{'t (s)':>9}  {'phase':<10} {'track':>5}  event",
    ]
    for e in r["events"]:
        track = "-" if e["track"] is None else str(e["track"])
        detail = f"  [{e['detail']}]" if e.get("detail") else ""
        lines.append(f"{e['t_s']:9.1f}  {e['phase']:<10} {track:>5}  {e['action']}{detail}")
    lines += [
        "",
        f"route {r['route'] or 'none'} -> landed at {r['destination'] or 'n/a'}; "
        f"ground delay {_fmt(r['ground_delay_s'], 's') if r['route'] else 'postponed'}",
        f"flight time {_fmt(r['flight_time_s'], 's', 1)}, air delay {_fmt(r['air_delay_s'], 's', 1)}, "
        f"total delay {_fmt(r['total_delay_s'], 's', 1)}",
        f"CPA {_fmt(r['cpa_m'], 'm')} (horizontal {_fmt(r['cpa_horizontal_m'], 'm')}, vertical "
        f"{_fmt(r['cpa_vertical_m'], 'm')}) at {_fmt(r['cpa_time_s'], 's', 1)}; "
        f"collision envelope entered: {'YES' if r['collision'] else 'no'}",
        f"hover time {r['hover_time_s']:.1f} s, path length {r['path_length_m'] / 1000:.2f} km",
    ]
    counts = {k: v for k, v in r.get("counters", {}).items() if v}
    if counts:
        lines.append(
            "track table counters (drops by reason, expiries): "
            + ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    islands = load_islands(args.islands)
    scenario = load_scenario(args.scenario, islands)
    result = fly(islands, scenario, args.config, cas=not args.no_cas, seed=args.seed)
    print(render(result, scenario.description))
    if args.json is not None:
        args.json.write_text(json.dumps(result.to_json(), indent=2) + "\n")
        print(f"wrote {args.json}", file=sys.stderr)
    return 0
