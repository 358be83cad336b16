"""``uamcas sitl``: the simulated vehicle, its intruders and sensor, on MAVLink/UDP."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import math
import signal
from pathlib import Path

from sim_vehicles.sitl import Sitl, log_summary
from uamcas_mav.islands import load_islands
from uamcas_mav.islands.configurations import CONFIGURATION_NAMES
from uamcas_mav.mavlink import signing
from uamcas_mav.mavlink.endpoint import parse_endpoint
from uamcas_mav.scenario import load_scenario
from uamcas_mav.status_file import write_status

DEFAULT_SCENARIO = Path(__file__).resolve().parent.parent / "scenarios/reference/route1.toml"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sitl", help="run the simulated vehicle over MAVLink/UDP", description=__doc__)
    p.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    p.add_argument("--config", choices=CONFIGURATION_NAMES, default="vectored_thrust")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--gcs", default="udpout:127.0.0.1:14550", help="ground station link (QGroundControl listens here)")
    p.add_argument("--api", default="udpout:127.0.0.1:14540", help="API link (MAVSDK listens here)")
    p.add_argument("--cas", default="udpout:127.0.0.1:14541", help="CAS daemon link")
    p.add_argument("--no-link", action="append", default=[], choices=("gcs", "api", "cas"), help="leave a link out")
    p.add_argument(
        "--stock-links",
        default="cas",
        help="comma-separated links that behave as a stock ArduPilot telemetry port: HEARTBEAT only until a "
        "client requests messages (SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM); '' for none",
    )
    p.add_argument(
        "--speedup",
        type=float,
        default=None,
        help="sim seconds per wall second (default 1; with --lockstep default as fast as possible); "
        "0: as fast as possible",
    )
    p.add_argument("--duration", type=float, default=3600.0, help="sim seconds to run")
    p.add_argument("--dt", type=float, default=0.05, help="physics step, seconds")
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="deterministic lockstep: the clock advances only when the companions on --lockstep-links "
        "have acknowledged the previous step (TIMESYNC echo, docs/sitl.md)",
    )
    p.add_argument("--lockstep-links", default="cas", help="comma-separated links whose companions take part")
    p.add_argument(
        "--lockstep-timeout",
        type=float,
        default=5.0,
        help="wall seconds before a silent companion is dropped from the lockstep; with none left, "
        "the run goes on as fast as the CPU allows",
    )
    p.add_argument(
        "--deny-mode",
        action="append",
        default=[],
        metavar="NAME",
        help="fault injection: refuse to enter this flight mode (e.g. GUIDED), as an autopilot with a "
        "failing pre-condition does; repeatable",
    )
    p.add_argument("--until-landed", action="store_true", help="stop at the first touch-down after a take-off")
    p.add_argument("--truth", type=Path, default=None, help="write the ground-truth log (JSON lines) here")
    p.add_argument("--islands", type=Path, default=None)
    p.add_argument(
        "--status-file", type=Path, default=None, help="rewrite this JSON every second (uamcas health: a health check)"
    )
    signing.add_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    args.speedup_default = args.speedup is None
    if args.speedup is None:
        args.speedup = 1.0
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    islands = load_islands(args.islands)
    scenario = load_scenario(args.scenario, islands)
    links = {name: parse_endpoint(getattr(args, name)) for name in ("gcs", "api", "cas") if name not in args.no_link}
    # 0 means as fast as possible; so does --lockstep unless a speedup is given (then: no faster than that)
    speedup = math.inf if args.speedup == 0 or (args.lockstep and args.speedup_default) else args.speedup
    sitl = Sitl(
        islands,
        scenario,
        args.config,
        seed=args.seed,
        links=links,
        speedup=speedup,
        dt_s=args.dt,
        lockstep_peers=_lockstep_links(args, links),
        lockstep_timeout_s=args.lockstep_timeout,
        stock_links=tuple(n.strip() for n in args.stock_links.split(",") if n.strip()),
        signing=signing.from_arguments(args),
    )
    sitl.until_landed = args.until_landed
    try:
        sitl.autopilot.deny_modes = {sitl.autopilot.modes.number(name) for name in args.deny_mode}
    except KeyError as exc:
        raise SystemExit(f"uamcas sitl: --deny-mode: no flight mode {exc} here") from None
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(_run_until_signal(sitl, args.duration, args.status_file))
    if args.truth is not None:
        sitl.write_truth(args.truth)
    log_summary(sitl)
    return 0


async def _status(sitl: Sitl, path: Path, running: asyncio.Task[None]) -> None:
    while not running.done():
        v = sitl.autopilot.vehicle
        write_status(path, {"sim_t_s": round(sitl.now_s, 2), "mode": sitl.autopilot.mode_name,
                            "landed": v.touchdown_s is not None, "links": sorted(sitl.links)})  # fmt: skip
        await asyncio.sleep(1.0)


def _lockstep_links(args: argparse.Namespace, links: dict) -> tuple[str, ...]:
    if not args.lockstep:
        return ()
    wanted = tuple(n.strip() for n in args.lockstep_links.split(",") if n.strip())
    unknown = [n for n in wanted if n not in links]
    if unknown:
        raise SystemExit(
            f"uamcas sitl: --lockstep-links names {unknown}, which are not links here ({', '.join(links)})"
        )
    return wanted


async def _run_until_signal(sitl: Sitl, duration_s: float, status_file: Path | None = None) -> None:
    """Run; on SIGTERM or SIGINT stop cleanly so that the counters above are still reported."""
    task = asyncio.create_task(sitl.run(duration_s), name="sitl")
    status = None
    if status_file is not None:  # a health check's: rewritten every wall second while the simulation runs
        status = asyncio.create_task(_status(sitl, status_file, task), name="status")
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, task.cancel)
    with contextlib.suppress(asyncio.CancelledError):
        await task
    if status is not None:
        status.cancel()
