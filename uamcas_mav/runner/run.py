"""``uamcas run``: fly a scenario and print its JSON result — ``--mode mavlink`` (the default) end to
end over MAVLink, the SITL and the CAS daemon as separate processes on free UDP ports in lockstep,
metrics from the SITL's ground truth; ``--mode inprocess`` the same decision core driven directly
(the campaign's fast path); ``--stack`` against a real flight stack's SITL.

Without CAS (``--no-cas``) a plain companion uploads the planned route and starts it on schedule.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import math
import signal
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from sim_vehicles.lockstep import MissionStarter
from sim_vehicles.sitl import SPECULATION, Sitl, log_summary
from uamcas_mav.errors import UamcasError
from uamcas_mav.islands import Islands, load_islands
from uamcas_mav.islands.configurations import CONFIGURATION_NAMES
from uamcas_mav.mavlink.endpoint import Endpoint, parse_endpoint
from uamcas_mav.mavlink.udp import BUSY_WAIT_S
from uamcas_mav.runner.cpu import allowed_cpus, one_cpu, two_cpus
from uamcas_mav.runner.launch import daemon_routes, start_logged, wait_listening
from uamcas_mav.runner.metrics import SITL_DT_S, metrics, write_run_json
from uamcas_mav.runner.processes import free_udp_port, stop
from uamcas_mav.runner.stacks import STACKS
from uamcas_mav.scenario import Scenario, load_scenario

_log = logging.getLogger("sitl")  # the run's own lines, in sitl.log beside the SITL's
MAX_FLIGHT_S = 4000.0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run", help="fly a scenario end to end over MAVLink (SITL + daemon, lockstep)", description=__doc__
    )
    p.add_argument("scenario", type=Path)
    p.add_argument("--config", choices=CONFIGURATION_NAMES, required=True)
    p.add_argument("--no-cas", action="store_true")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--mode",
        choices=("mavlink", "inprocess"),
        default="mavlink",
        help="over MAVLink (SITL + daemon, lockstep) or in process (the decision core driven directly)",
    )
    p.add_argument("--json", type=Path, default=None, help="write the result here")
    p.add_argument(
        "--workdir",
        type=Path,
        default=None,
        help="--mode mavlink: keep the run's files here (sitl.log with the lockstep's speed, daemon.log, the "
        "daemon's events, stats and .tlog, truth.jsonl); default: a new temporary folder",
    )
    p.add_argument("--mqtt", default=None, metavar="URL", help="the daemon publishes its events to this broker")
    p.add_argument(
        "--busy-wait",
        action="store_true",
        help="--mode mavlink: the SITL and the daemon each on a processor of its own, polling for the other's "
        "datagrams instead of sleeping: faster where two processors are free, and keeps both busy for the flight",
    )
    p.add_argument(
        "--speculation",
        choices=SPECULATION,
        default=None,
        help="--mode mavlink: the SITL takes the next step while the daemon works on this one, undone when the "
        "daemon's answer changes it (the same flight, frame for frame); default: on with --busy-wait, else off; "
        "undo: every such step undone, replayed from a checkpoint and taken again (the test of the SITL's snapshot "
        "and replay)",
    )
    p.add_argument(
        "--plot", action="store_true", help="--mode mavlink: also write flight.png and flight.kml (uamcas plot)"
    )
    p.add_argument(
        "--stack",
        choices=STACKS,
        default=None,
        help="fly against a real flight stack's SITL (UAMCAS_ARDUPILOT_DIR / UAMCAS_PX4_DIR, default "
        "../shared/ardupilot, ../shared/px4) with the daemon free-running and `uamcas emit` for the intruders",
    )
    p.add_argument("--speedup", type=float, default=10.0, help="--stack: the stack's speed-up")
    p.add_argument(
        "--traffic",
        choices=("autopilot", "direct", "both"),
        default="autopilot",
        help="--stack: the daemon's tracks from the autopilot's forwarded ADS-B, its own --traffic input, or both",
    )
    p.add_argument(
        "--gcs-start", action="store_true", help="--stack: a ground station starts the flight; the daemon acquires it"
    )
    p.add_argument(
        "--reference-s", type=float, default=None, help="--stack: the route's flight time on that stack without CAS"
    )
    p.set_defaults(func=main)


def fly(
    islands: Islands,
    scenario_path: Path,
    configuration: str,
    *,
    cas: bool = True,
    seed: int = 0,
    workdir: Path | None = None,
    speedup: float = 0.0,
    gcs: str | None = None,
    mqtt: str | None = None,
    islands_dir: Path | None = None,
    busy_wait: bool = False,
    speculation: str | None = None,
) -> dict[str, Any]:
    """Fly and measure. ``speedup`` 0: as fast as the lockstep allows; N: no faster than N x real time
    (to watch the flight on a GCS at ``gcs``, e.g. ``udpout:127.0.0.1:14550``). ``busy_wait``: the pair
    on two processors, polling (``runner/cpu.py``); with one processor allowed, as without it.
    ``speculation`` (``sim_vehicles.sitl``): None, on with ``busy_wait`` (the SITL steps ahead while the
    daemon works on its processor), else off."""
    scenario = load_scenario(scenario_path, islands)
    work = Path(workdir or tempfile.mkdtemp(prefix="uamcas-run-"))
    work.mkdir(parents=True, exist_ok=True)
    truth, events = work / "truth.jsonl", work / "daemon" / "events.jsonl"
    port = free_udp_port()
    links = {"cas": parse_endpoint(f"udpout:127.0.0.1:{port}")}
    if gcs:
        links["gcs"] = parse_endpoint(gcs)
    duration_s = scenario.departure_s + 1200.0 + MAX_FLIGHT_S
    with _logging_to(work / "sitl.log", "sitl"):
        if busy_wait and not cas:
            _log.warning("--busy-wait: no daemon to poll for without CAS (the companion is in process): ignored")
            busy_wait = False
        if busy_wait and len(allowed_cpus()) < 2:
            _log.warning("--busy-wait needs two processors and this process may use one: the pair shares it, asleep")
            busy_wait = False
        if cas:
            daemon = start_logged(
                [
                    "daemon",
                    "--master",
                    f"udpin:127.0.0.1:{port}",
                    "--config",
                    configuration,
                    "--depart-at",
                    str(scenario.departure_s),
                    "--routes",
                    daemon_routes(scenario),
                    "--log-dir",
                    str(events.parent),
                    "--lockstep",
                    "--sensor-range",  # the SITL's sensor is the scenario's: its range is stated
                    str(scenario.sensor.range_m),
                    *(["--mqtt", mqtt] if mqtt else []),
                    *(["--islands", str(islands_dir)] if islands_dir else []),
                    *(["--busy-wait"] if busy_wait else []),
                ],
                work / "daemon.log",
            )
            try:
                sitl = _sitl(islands, scenario, configuration, seed, links, speedup,  # while the daemon starts
                             busy_wait_s=BUSY_WAIT_S if busy_wait else 0.0, speculation=speculation)  # fmt: skip
                wait_listening(work / "daemon.log", daemon)
                # the pair runs one at a time: one processor, no cross-CPU wake-ups; busy-waiting, two
                with two_cpus(daemon.pid) if busy_wait else one_cpu(daemon.pid) as cpus:
                    _log.info("lockstep pair on processor(s) %s%s", cpus, ", busy-waiting" if busy_wait else "")
                    asyncio.run(sitl.run(duration_s))
            finally:
                stop(daemon)
        else:
            sitl = _sitl(islands, scenario, configuration, seed, links, speedup)
            asyncio.run(_fly_without_cas(islands, scenario, port, sitl, duration_s))
        log_summary(sitl)
    sitl.write_truth(truth)
    samples = sitl.truth_rows()
    ev = [json.loads(line) for line in events.read_text().splitlines()] if events.exists() else []
    result = metrics(islands, scenario, configuration, cas, seed, samples, ev)
    write_run_json(work, scenario_path, scenario.name, configuration, cas, result)
    return result


def _sitl(
    islands: Islands,
    scenario: Scenario,
    configuration: str,
    seed: int,
    links: dict[str, Endpoint],
    speedup: float,
    busy_wait_s: float = 0.0,
    speculation: str | None = None,
) -> Sitl:
    """The SITL runs in this process (the daemon in its own): no second start-up, and the truth is
    measured from memory rather than read back from the file it is also written to."""
    sitl = Sitl(islands, scenario, configuration, seed=seed, links=links, speedup=speedup or math.inf,
                dt_s=SITL_DT_S, lockstep_peers=("cas",), busy_wait_s=busy_wait_s,
                speculation=speculation or ("on" if busy_wait_s else "off"))  # fmt: skip
    sitl.until_landed = True
    return sitl


async def _fly_without_cas(islands: Islands, scenario: Scenario, port: int, sitl: Sitl, duration_s: float) -> None:
    starter = MissionStarter(islands, scenario.route, f"udpin:127.0.0.1:{port}", start_at_s=scenario.departure_s)
    sitl.companions_in_process = True  # the starter answers the lockstep as a task of this loop
    async with starter.companion:
        await sitl.run(duration_s)


@contextlib.contextmanager
def _logging_to(path: Path, name: str) -> Iterator[None]:
    """The in-process SITL's log in the run's folder, as ``uamcas sitl`` would have written it."""
    handler = logging.FileHandler(path)
    handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
    log = logging.getLogger(name)
    level, log.level = log.level, logging.INFO
    log.addHandler(handler)
    try:
        yield
    finally:
        log.removeHandler(handler)
        log.setLevel(level)
        handler.close()


def main(args: argparse.Namespace) -> int:
    islands = load_islands()
    if args.mode == "inprocess" and args.stack is not None:
        raise UamcasError("--stack flies over MAVLink: it takes no --mode inprocess")
    if args.busy_wait and (args.mode == "inprocess" or args.stack is not None or args.no_cas):
        raise UamcasError("--busy-wait is for the built-in SITL's lockstep with the daemon (--mode mavlink, "
                          "no --stack, no --no-cas)")  # fmt: skip
    if args.mode == "inprocess":
        from uamcas_mav.runner.inprocess import fly as fly_fast

        scenario = load_scenario(args.scenario, islands)
        result = fly_fast(islands, scenario, args.config, cas=not args.no_cas, seed=args.seed).to_json()
    elif args.stack is not None:
        from uamcas_mav.runner.stack import fly_on_stack  # imports this module: here, not at the top

        # SIGTERM unwinds like Ctrl-C, so the stack, the daemon and the emitter are stopped by their PIDs
        signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))

        result = fly_on_stack(islands, args.scenario, args.config, args.stack, cas=not args.no_cas,
                              gcs_start=args.gcs_start, seed=args.seed, speedup=args.speedup,
                              reference_s=args.reference_s, traffic=args.traffic)  # fmt: skip
    else:
        work = args.workdir or Path(tempfile.mkdtemp(prefix="uamcas-run-"))
        result = fly(islands, args.scenario, args.config, cas=not args.no_cas, seed=args.seed, mqtt=args.mqtt,
                     workdir=work, busy_wait=args.busy_wait, speculation=args.speculation)  # fmt: skip
        if args.plot:
            from uamcas_mav.ops.plot import plot_run

            for path in plot_run(work, islands):
                print(f"wrote {path}", file=sys.stderr)
    text = json.dumps(result, indent=2)
    if args.json is not None:
        args.json.write_text(text + "\n")
    else:
        print(text)
    return 0
