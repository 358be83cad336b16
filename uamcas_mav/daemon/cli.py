"""``uamcas daemon``: the CAS companion on a MAVLink link."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
from pathlib import Path

from uamcas_mav.daemon.app import Daemon
from uamcas_mav.islands import load_islands
from uamcas_mav.islands.configurations import CONFIGURATION_NAMES
from uamcas_mav.mavlink.endpoint import parse_endpoint


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("daemon", help="run the CAS companion on a MAVLink link", description=__doc__)
    p.add_argument("--master", default="udpin:0.0.0.0:14541", help="the autopilot link (pymavlink or MAVSDK URL)")
    p.add_argument("--config", choices=CONFIGURATION_NAMES, required=True)
    p.add_argument(
        "--depart-at",
        type=float,
        default=None,
        help="scheduled departure (sim s): run the take-off delay check, then upload and start the route",
    )
    p.add_argument("--routes", default="route1,route2", help="preferred and alternate route")
    p.add_argument("--events", type=Path, default=None, help="write the decision events (JSON lines) here on exit")
    p.add_argument("--islands", type=Path, default=None)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    routes = tuple(r.strip() for r in args.routes.split(","))
    if len(routes) != 2:
        raise SystemExit("uamcas daemon: --routes takes two routes, preferred and alternate")
    daemon = Daemon(
        load_islands(args.islands),
        args.config,
        parse_endpoint(args.master),
        departure_s=args.depart_at,
        routes=routes,
        event_log=args.events,
    )  # type: ignore[arg-type]

    async def main() -> None:
        task = asyncio.create_task(daemon.run(), name="daemon")
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, task.cancel)
        with contextlib.suppress(asyncio.CancelledError):
            await task

    asyncio.run(main())
    logging.getLogger("uamcas.daemon").info(
        "stopped: %s; track inputs: %s", dict(daemon.stats), dict(daemon.engine.tracks.drops)
    )
    return 0
