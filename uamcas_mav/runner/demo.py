"""``uamcas demo``: SPEC scenario 5 (a drone head-on at L1) flown end to end over MAVLink — the SITL
and the CAS daemon as separate processes in lockstep — then a readable summary.

With ``--speedup 1`` a ground station listening on UDP 14550 (QGroundControl's default) shows the
flight in real time: the vehicle, the drone (ADSB_VEHICLE) and the daemon's STATUSTEXT alerts.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from uamcas_mav.islands import load_islands
from uamcas_mav.islands.configurations import CONFIGURATION_NAMES
from uamcas_mav.runner.decide import render
from uamcas_mav.runner.run import fly
from uamcas_mav.scenario import load_scenario

SCENARIO_5 = Path(__file__).resolve().parent.parent.parent / "scenarios/airborne/05_drone_headon_predictable.toml"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="scenario 5 end to end over MAVLink, with a readable summary", description=__doc__)
    p.add_argument("--config", choices=CONFIGURATION_NAMES, default="vectored_thrust")
    p.add_argument("--speedup", type=float, default=0.0, help="0: as fast as the lockstep allows; 1: real time")
    p.add_argument("--gcs", default="udpout:127.0.0.1:14550", help="where a ground station can watch")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    islands = load_islands()
    scenario = load_scenario(SCENARIO_5, islands)
    print(f"flying {scenario.name} with {args.config} over MAVLink (SITL + CAS daemon, lockstep) ...", flush=True)
    result = fly(islands, SCENARIO_5, args.config, cas=True, speedup=args.speedup, gcs=args.gcs)
    print(render(result, scenario.description))
    return 0
