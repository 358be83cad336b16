"""``uamcas emit``: a scenario's intruders for any vehicle — the built-in SITL's encounters, placed
relative to a real flight (``sim_vehicles.follow``), sent as ADSB_VEHICLE where a detection sensor
would send them: into the flight stack's ADS-B port (ArduPilot SERIAL1; PX4's GCS link), which
forwards them to the companion, or straight to the daemon's ``--traffic`` input.

It follows the vehicle's GLOBAL_POSITION_INT on ``--ownship`` (asking for it: a stock ArduPilot
port sends nothing unasked), steps the intruders on the autopilot's clock, and writes its ground
truth (``--truth``: one JSON line per own-state update, the SITL's format — own position from the
autopilot, intruders from the emitter), so ``uamcas run --stack`` measures CPA the same way.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import math
import signal
import time
from collections import Counter
from contextlib import AsyncExitStack
from pathlib import Path
from typing import IO, Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_vehicles.emitter import adsb_messages
from sim_vehicles.follow import FlightFollower
from uamcas_mav.daemon.inputs import OwnTracker
from uamcas_mav.islands import Islands, load_islands
from uamcas_mav.islands.configurations import CONFIGURATION_NAMES
from uamcas_mav.mavlink import signing as signing_options
from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.endpoint import Endpoint, parse_endpoint
from uamcas_mav.mavlink.link import Link, open_link
from uamcas_mav.mavlink.peer import autopilot_rule
from uamcas_mav.mavlink.signing import Signing, timestamp_of
from uamcas_mav.scenario import load_scenario

M = mavlink
_log = logging.getLogger("uamcas.emit")
REQUEST_EVERY_S = 2.0  # ask for the own-state streams again until they flow
LANDED_LINGER_S = 5.0  # --until-landed: stop this long (autopilot time) after the touch-down
READY = "emitter following"  # logged once the links are up


class Emitter:
    def __init__(
        self,
        islands: Islands,
        follower: FlightFollower,
        to: list[Endpoint],
        ownship: Endpoint,
        *,
        system: int = 1,
        truth: IO[str] | None = None,
        until_landed: bool = False,
        until_passed: bool = False,
        signing: Signing | None = None,
    ) -> None:
        self.islands = islands
        self.follower = follower
        self.frame = islands.geography.frame
        self.codec = Codec(system, M.MAV_COMP_ID_ADSB)
        self.signing = signing
        if signing is not None:
            self.codec.use_signing(signing, 0, time.time())
        self.to, self.ownship = to, ownship
        self.own = OwnTracker(self.frame)
        self.truth = truth
        self.until_landed = until_landed
        self.until_passed = until_passed
        self.stats: Counter[str] = Counter()
        self.done = asyncio.Event()
        self._to_links: list[Link] = []
        self._own_link: Link | None = None
        self._autopilot: tuple[int, int] | None = None
        self._last_request = -math.inf
        self._last_gpi_wall = -math.inf
        self._was_airborne = False
        self._landed_at: float | None = None

    async def run(self) -> None:
        async with AsyncExitStack() as stack:
            own = open_link(self.ownship, self.codec, self._on_own, "own", peer_rule=autopilot_rule())
            self._own_link = await stack.enter_async_context(own)
            for ep in self.to:
                if ep == self.ownship:
                    self._to_links.append(self._own_link)
                else:
                    link = open_link(ep, self.codec, self._on_other, f"to {ep}")
                    self._to_links.append(await stack.enter_async_context(link))
            _log.info("%s %s, sending to %s", READY, self.ownship, ", ".join(str(e) for e in self.to))
            while not self.done.is_set():
                self._heartbeat()
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self.done.wait(), 1.0)

    def _heartbeat(self) -> None:
        self.codec.tick(timestamp_of(time.time()))  # signed: the timestamps follow the wall clock
        hb = self.codec.mav.heartbeat_encode(M.MAV_TYPE_ADSB, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
        for link in {id(x): x for x in (self._own_link, *self._to_links) if x is not None}.values():
            link.send(hb)
        if self._autopilot is not None and time.monotonic() - self._last_gpi_wall > REQUEST_EVERY_S:
            self._request_streams()

    def _request_streams(self) -> None:
        assert self._autopilot is not None and self._own_link is not None
        self._last_request = time.monotonic()
        self.stats["stream_requests"] += 1
        for msg_id, hz in ((M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 10.0), (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1.0)):
            cmd = M.MAV_CMD_SET_MESSAGE_INTERVAL
            params = (msg_id, 1e6 / hz, 0, 0, 0, 0, 0)
            self._own_link.send(self.codec.mav.command_long_encode(*self._autopilot, cmd, 0, *params))

    def _on_other(self, msg: Any, link: Link) -> None:
        self.stats[f"ignored_{msg.get_type()}"] += 1

    def _on_own(self, msg: Any, link: Link) -> None:
        t = msg.get_type()
        if t == "HEARTBEAT" and msg.autopilot != M.MAV_AUTOPILOT_INVALID and self._autopilot is None:
            self._autopilot = (msg.get_srcSystem(), msg.get_srcComponent())
            self._request_streams()
        if self._autopilot is None or msg.get_srcSystem() != self._autopilot[0]:
            return
        if t == "GLOBAL_POSITION_INT":
            self._last_gpi_wall = time.monotonic()
            self.own.update(msg)
            self._step()
        elif t in ("HEARTBEAT", "EXTENDED_SYS_STATE", "ATTITUDE"):
            self.own.update(msg)

    def _step(self) -> None:
        o = self.own
        pos = np.array([o.x_m, o.y_m, o.z_m])
        vel = np.array([o.ve, o.vn, o.vu])
        if not (np.isfinite(pos).all() and np.isfinite(vel).all()):
            self.stats["own_state_invalid"] += 1
            return
        airborne = not o.on_ground
        batch = self.follower.step(o.t_s, pos, vel, airborne)
        if len(batch):
            for m in adsb_messages(batch, self.frame, self.codec.mav):
                for link in self._to_links:
                    link.send(m)
            self.stats["reports"] += len(batch)
        if self.truth is not None:
            line = {"t_s": round(o.t_s, 3), "own": [o.x_m, o.y_m, o.z_m], "intruders": self.follower.truth(),
                    "landed": not airborne}  # fmt: skip
            self.truth.write(json.dumps(line) + "\n")
        self._was_airborne |= airborne
        if self.until_passed and self.follower.passed(pos, vel):
            self.done.set()
        if self.until_landed and self._was_airborne and not airborne:
            self._landed_at = o.t_s if self._landed_at is None else self._landed_at
            if o.t_s - self._landed_at >= LANDED_LINGER_S:
                self.done.set()
        elif airborne:
            self._landed_at = None


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("emit", help="send a scenario's intruders for a real vehicle", description=__doc__)
    p.add_argument("scenario", type=Path)
    p.add_argument("--to", required=True, action="append", help="where ADSB_VEHICLE goes (repeatable): the "
                   "stack's ADS-B port or the daemon's "
                   "--traffic input (tcp:127.0.0.1:5762, udpout:127.0.0.1:18570, udpout:127.0.0.1:14560)")  # fmt: skip
    p.add_argument("--ownship", default=None, help="where the vehicle's GLOBAL_POSITION_INT comes from (default: --to)")
    p.add_argument("--config", choices=CONFIGURATION_NAMES, default="multicopter")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--system", type=int, default=1, help="MAVLink system id of the emitter (component 156)")
    p.add_argument("--truth", type=Path, default=None, help="ground truth, JSON lines (the SITL's format)")
    p.add_argument("--until-landed", action="store_true", help="stop once the vehicle has flown and landed")
    p.add_argument(
        "--until-passed",
        action="store_true",
        help="stop once every intruder has appeared and passed (opening, beyond 3 km): a baseline's CPA",
    )
    p.add_argument("--islands", type=Path, default=None)
    signing_options.add_arguments(p)
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    islands = load_islands(args.islands)
    scenario = load_scenario(args.scenario, islands)
    follower = FlightFollower(islands, scenario, args.config, args.seed)
    to = [parse_endpoint(u) for u in args.to]
    ownship = parse_endpoint(args.ownship) if args.ownship else to[0]
    with contextlib.ExitStack() as files:
        truth = files.enter_context(args.truth.open("w", buffering=1)) if args.truth else None
        emitter = Emitter(islands, follower, to, ownship, system=args.system, truth=truth,
                          until_landed=args.until_landed, until_passed=args.until_passed,
                          signing=signing_options.from_arguments(args))  # fmt: skip

        async def run() -> None:
            task = asyncio.create_task(emitter.run(), name="emitter")
            loop = asyncio.get_running_loop()
            for sig in (signal.SIGTERM, signal.SIGINT):
                loop.add_signal_handler(sig, task.cancel)
            with contextlib.suppress(asyncio.CancelledError):
                await task

        asyncio.run(run())
    _log.info("stopped: placed %s; %s", json.dumps(follower.placed), dict(emitter.stats))
    return 0
