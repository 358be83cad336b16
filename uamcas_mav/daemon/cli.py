"""``uamcas daemon``: the CAS companion on a MAVLink link (docs/daemon.md)."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import datetime
import gc
import json
import logging
import math
import signal
from pathlib import Path

from uamcas_mav.daemon import hugepages
from uamcas_mav.daemon.app import Daemon
from uamcas_mav.errors import UamcasError
from uamcas_mav.islands import load_islands
from uamcas_mav.islands.configurations import CONFIGURATION_NAMES
from uamcas_mav.mavlink import signing
from uamcas_mav.mavlink.endpoint import parse_endpoint
from uamcas_mav.mqtt.publisher import parse_mqtt_url, tls_context


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("daemon", help="run the CAS companion on a MAVLink link", description=__doc__)
    p.add_argument(
        "--master",
        default="udpin:0.0.0.0:14541",
        help="the autopilot link, pymavlink or MAVSDK spelling: udpin:0.0.0.0:14541, udpin://0.0.0.0:14541, "
        "udpout:HOST:PORT, tcp:127.0.0.1:5760, /dev/ttyUSB0,57600, serial:///dev/ttyUSB0:57600",
    )
    p.add_argument(
        "--traffic",
        default=None,
        metavar="URL",
        help="a second MAVLink input carrying ADSB_VEHICLE (a detection sensor on its own port, e.g. "
        "udpin:0.0.0.0:14560); de-duplicated with the autopilot's forwarded traffic by ICAO address",
    )
    p.add_argument("--config", choices=CONFIGURATION_NAMES, required=True)
    p.add_argument("--mqtt", default=None, metavar="URL",
                   help="publish events to this broker: mqtt://[USER[:PASSWORD]@]HOST[:PORT], mqtts://... for TLS")
    p.add_argument("--mqtt-ca", type=Path, default=None, metavar="FILE",
                   help="mqtts: the CA certificate(s) to trust for the broker (default: the system's)")
    p.add_argument("--mqtt-password-file", type=Path, default=None, metavar="FILE",
                   help="the broker password, from a file (not on the command line, where ps shows it)")  # fmt: skip
    p.add_argument("--vehicle-id", default="sys1", help="this vehicle's name in the MQTT topic tree")
    p.add_argument(
        "--log-dir",
        type=Path,
        default=None,
        help="write session.tlog (MAVProxy/MAVExplorer), events.jsonl, stats.json and the MQTT outbox here",
    )
    p.add_argument(
        "--depart-at",
        type=float,
        default=None,
        help="scheduled departure on the autopilot's clock (s since boot; sim s for the SITL): run the "
        "take-off delay check, then upload and start the route",
    )
    p.add_argument("--routes", default="route1,route2", help="preferred and alternate route")
    p.add_argument(
        "--sensor-range",
        type=float,
        default=None,
        metavar="M",
        help="the detection sensor's stated range: a track first seen inside the warning envelope is then "
        "suspect (no manoeuvre before it is confirmed; docs/security.md). Default: no stated range (ADS-B)",
    )
    p.add_argument(
        "--lockstep", action="store_true", help="step on the built-in SITL's lockstep TIMESYNC (docs/sitl.md)"
    )
    p.add_argument(
        "--busy-wait",
        action="store_true",
        help="poll the --master UDP link after each datagram instead of sleeping, for 5 ms with --lockstep (a "
        "lockstep SITL on another free processor gets its answers without wake-ups: uamcas run --busy-wait), else "
        "for 250 ms (through a sensor's gaps: the decision is not taken cold); burns a processor while data comes",
    )
    p.add_argument("--islands", type=Path, default=None)
    p.add_argument(
        "--status-file", type=Path, default=None, help="rewrite this JSON every second (uamcas health: a health check)"
    )
    p.add_argument(
        "--log-format",
        choices=("text", "json"),
        default="text",
        help="json: one JSON object a line (t, level, logger, msg) for a log shipper",
    )
    signing.add_arguments(p)
    p.set_defaults(func=run)


class JsonLines(logging.Formatter):
    """One JSON object a line: the time (ISO 8601, UTC), level, logger and message (and the traceback)."""

    def format(self, record: logging.LogRecord) -> str:
        t = datetime.datetime.fromtimestamp(record.created, datetime.UTC).isoformat(timespec="milliseconds")
        line = {"t": t, "level": record.levelname, "logger": record.name, "msg": record.getMessage()}
        if record.exc_info:
            line["exc"] = self.formatException(record.exc_info)
        return json.dumps(line)


def run(args: argparse.Namespace) -> int:
    if args.log_format == "json":
        handler = logging.StreamHandler()
        handler.setFormatter(JsonLines())
        logging.basicConfig(level=logging.INFO, handlers=[handler])
    else:
        logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    islands = load_islands(args.islands)
    routes = tuple(r.strip() for r in args.routes.split(","))
    if len(routes) != 2:
        raise UamcasError("--routes takes two routes, preferred and alternate (e.g. route1,route2)")
    unknown = [r for r in routes if r not in islands.geography.routes]
    if unknown:
        raise UamcasError(f"--routes: no route {', '.join(unknown)} (known: {', '.join(islands.geography.routes)})")
    if args.depart_at is not None and not (math.isfinite(args.depart_at) and args.depart_at >= 0):
        raise UamcasError(f"--depart-at {args.depart_at:g}: a departure time is seconds >= 0 of the autopilot's clock")
    if args.sensor_range is not None and not (math.isfinite(args.sensor_range) and args.sensor_range > 0):
        raise UamcasError(f"--sensor-range {args.sensor_range:g}: a range is metres > 0")
    if args.busy_wait and parse_endpoint(args.master).kind not in ("udpin", "udpout"):
        raise UamcasError(f"--busy-wait polls a UDP link; --master {args.master} is not one")
    mqtt_password = None
    if args.mqtt:
        broker = parse_mqtt_url(args.mqtt)  # a bad URL is an error now, not a reconnect loop later
        if args.mqtt_ca is not None and not broker.tls:
            raise UamcasError("--mqtt-ca needs an mqtts:// broker URL")
        if args.mqtt_ca is not None:
            tls_context(args.mqtt_ca)  # an unreadable CA file too
        if args.mqtt_password_file is not None:
            try:
                mqtt_password = args.mqtt_password_file.read_text().strip()
            except OSError as exc:
                raise UamcasError(f"--mqtt-password-file {args.mqtt_password_file}: {exc.strerror}") from None
    elif args.mqtt_ca is not None or args.mqtt_password_file is not None:
        raise UamcasError("--mqtt-ca and --mqtt-password-file need --mqtt URL")
    daemon = Daemon(
        islands,
        args.config,
        parse_endpoint(args.master),
        departure_s=args.depart_at,
        routes=routes,  # type: ignore[arg-type]
        log_dir=args.log_dir,
        lockstep=args.lockstep,
        mqtt_url=args.mqtt,
        mqtt_ca=args.mqtt_ca,
        mqtt_password=mqtt_password,
        vehicle_id=args.vehicle_id,
        traffic=parse_endpoint(args.traffic) if args.traffic else None,
        status_file=args.status_file,
        signing=signing.from_arguments(args),
        sensor_range_m=args.sensor_range,
        busy_wait=args.busy_wait,
    )

    # What start-up built (islands, pymavlink's dialect, pyproj) lives as long as the process: out of the
    # collector's sight, a full collection no longer walks it between a track report and its command.
    gc.collect()
    gc.freeze()
    logging.getLogger("uamcas.daemon").info("heap: %s", hugepages.heap())

    async def main() -> None:
        task = asyncio.create_task(daemon.run(), name="daemon")
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, task.cancel)
        with contextlib.suppress(asyncio.CancelledError):
            await task

    asyncio.run(main())
    logging.getLogger("uamcas.daemon").info("stopped: %s", json.dumps(daemon.counters(), sort_keys=True))
    return 0
