"""What an encounter script (``scenarios/encounters/``) needs around MAVSDK 4: connect to any MAVLink
vehicle, fly a route as a pilot would (MissionRaw upload in the stack's convention, arm, start),
record what the vehicle reports while UAM-CAS (a separate daemon) avoids, and judge the flight on
stated criteria, printing one verdict line. docs/encounters.md shows a script in 30 lines.

Everything is recorded by MAVSDK subscriptions in the background, so a check reads what the vehicle
did, not what the script happened to be awake for. The CPA is judged from the ADS-B reports the
vehicle passes on (MAVSDK's Transponder) against its own positions: what an operator can check
without the simulator's truth.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import signal
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.asyncio.plugins.transponder import TransponderAsync
from mavsdk.plugins.mission_raw import MissionItem
from mavsdk.plugins.telemetry import FlightMode

from uamcas_mav.geo.frame import geodesic_distance_m
from uamcas_mav.islands import Islands, load_islands
from uamcas_mav.mavlink.route_mission import route_mission, stack_mission
from uamcas_mav.mavlink.udp import own_udp_drops

LEVELS = ("none", "caution", "warning", "collision")
MAV_AUTOPILOT_PX4 = 12
FRAME_GLOBAL_RELATIVE_ALT_INT = 6


@dataclass
class Check:
    ok: bool
    text: str
    judged: bool = True  # False: left out of the verdict, and the line says so (``--until-resumed``)


@dataclass
class Flight:
    """What the vehicle reported, in arrival order."""

    positions: list[tuple[float, Any]] = field(default_factory=list)  # (monotonic s, Position)
    traffic: list[tuple[float, Any]] = field(default_factory=list)  # (monotonic s, AdsbVehicle)
    modes: list[str] = field(default_factory=list)  # each change
    cas_texts: list[str] = field(default_factory=list)  # STATUSTEXT, long ones put together by MAVSDK
    progress: Any = None  # the last MissionProgress
    mission_total = 0  # items of a mission read back (--watch), when the progress has no total
    took_off = False
    landed = False
    landed_position: Any = None


class Encounter:
    """``async with Encounter(args) as enc``: MAVSDK connected to ``--connect`` and recording."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.islands: Islands = load_islands(None)
        self.configuration = self.islands.configurations[args.config]
        self.flight = Flight()
        self.px4 = False
        self._tasks: list[asyncio.Task[None]] = []
        self._seps: list[tuple[float, float, int, int]] = []
        self._seps_done = 0  # traffic reports worked into _seps

    async def __aenter__(self) -> Encounter:
        self._sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        await self._sdk.__aenter__()
        await self._sdk.add_any_connection(self.args.connect)
        self.system = await self._sdk.first_autopilot(self.args.connect_timeout)
        if self.system is None:
            raise SystemExit(f"FAIL no autopilot on {self.args.connect} within {self.args.connect_timeout:.0f} s")
        s = self.system
        self.telemetry, self.action, self.mission = TelemetryAsync(s), ActionAsync(s), MissionRawAsync(s)
        self.transponder, self.direct = TransponderAsync(s), MavlinkDirectAsync(s)
        self.px4 = await self._autopilot_is_px4()
        # A stock ArduPilot port sends little until asked (its SRn rates): ask for what the checks read.
        # (PX4's links stream by their mode; a refusal there changes nothing.)
        tel = self.telemetry
        asks = (tel.set_rate_position, tel.set_rate_in_air, tel.set_rate_landed_state,
                self.transponder.set_rate_transponder)  # fmt: skip
        for ask, hz in zip(asks, (10.0, 1.0, 1.0, 10.0), strict=True):
            with contextlib.suppress(Exception):
                await ask(hz)
        f = self.flight
        self._record(self.telemetry.subscribe_position(), lambda p: f.positions.append((time.monotonic(), p)))
        self._record(self.transponder.subscribe_transponder(), lambda a: f.traffic.append((time.monotonic(), a)))
        self._record(self.telemetry.subscribe_flight_mode(), self._mode)
        self._record(self.telemetry.subscribe_in_air(), self._in_air)
        self._record(self.mission.subscribe_mission_progress(), lambda p: setattr(f, "progress", p))
        self._record(self.telemetry.subscribe_status_text(), lambda t: f.cas_texts.append(t.text))
        return self

    async def _autopilot_is_px4(self) -> bool:
        """From the autopilot's own HEARTBEAT (component 1: the CAS's and the sensor's say nothing of it)."""
        beats = self.direct.subscribe_message("HEARTBEAT")
        try:
            async with asyncio.timeout(self.args.connect_timeout):
                async for hb in beats:
                    if hb.component_id == 1:
                        return f'"autopilot":{MAV_AUTOPILOT_PX4}' in hb.fields_json.replace(" ", "")
        except TimeoutError:
            raise SystemExit(f"FAIL no autopilot HEARTBEAT on {self.args.connect}") from None
        finally:
            await beats.aclose()
        return False

    async def __aexit__(self, *exc: object) -> None:
        for t in self._tasks:
            t.cancel()
        await self._sdk.__aexit__(*exc)

    def _record(self, stream: Any, on: Callable[[Any], None]) -> None:
        async def pump() -> None:
            async for item in stream:
                on(item)

        self._tasks.append(asyncio.create_task(pump()))

    def _mode(self, mode: Any) -> None:
        name = FlightMode(mode).name
        if not self.flight.modes or self.flight.modes[-1] != name:
            self.flight.modes.append(name)

    def _in_air(self, in_air: bool) -> None:
        """Landed: the first "not in air" after a take-off, kept (a stack's in-air flag can flicker after
        touch-down), with where it happened."""
        f = self.flight
        f.took_off |= in_air
        if f.took_off and not in_air and not f.landed:
            f.landed = True
            f.landed_position = f.positions[-1][1] if f.positions else None

    # ------------------------------------------------------------------ flying
    async def start_route(self, route: str) -> None:
        """Upload the route as the stack expects it (docs/stacks.md), arm and start it, as a pilot does.
        With ``--watch`` someone else starts the flight (the daemon's own ``--depart-at``): nothing is sent."""
        if self.args.watch:
            self._tasks.append(asyncio.create_task(self._learn_mission()))
            return
        items = stack_mission(route_mission(self.islands.geography, route), "px4" if self.px4 else "ardupilot")
        await self.mission.upload_mission([_item(k, it) for k, it in enumerate(items)])
        deadline = time.monotonic() + 120.0
        # A stack refuses to arm until its pre-arm checks pass (EKF, GPS); ArduCopter arms in STABILIZE
        # before its EKF has the position AUTO needs ("Mode change to AUTO failed: requires position"),
        # and disarms on the ground a few seconds later: both asked again until the start is taken.
        while True:
            try:
                await self.action.arm()
                await self.mission.start_mission()
                return
            except Exception as exc:
                if time.monotonic() > deadline:
                    raise
                print(f"start refused ({exc}); asking again in 2 s", flush=True)
                await asyncio.sleep(2.0)

    async def _learn_mission(self) -> None:
        """Watching: the mission someone else uploaded, read back once the flight is up (MAVSDK's
        mission progress knows no total for a mission it did not transfer)."""
        while not self.flight.took_off:
            await asyncio.sleep(0.5)
        for _ in range(5):
            try:
                self.flight.mission_total = len(await self.mission.download_mission())
                return
            except Exception:  # a transfer can time out on a busy link: ask again
                await asyncio.sleep(2.0)

    async def until_landed(self, timeout_s: float) -> None:
        """Until the landing, the time-out, or SIGINT / SIGTERM: a stopped script still judges what it
        recorded (a CI run that ends the flight once the encounter is over). With ``--until-resumed``,
        until the CAS has handed the vehicle back to its mission and the traffic is behind it."""
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        try:
            end = time.monotonic() + timeout_s
            while not self.flight.landed and not stop.is_set() and time.monotonic() < end:
                if self.args.until_resumed and self.resumed_and_clear():
                    return
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(stop.wait(), 0.2)
        finally:
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.remove_signal_handler(sig)

    def resumed_and_clear(self, avoid_mode: str = "OFFBOARD") -> bool:
        """Back in MISSION after the avoidance, and every track's last report outside the caution
        envelope and farther than its closest so far: the closest approach is behind the vehicle."""
        modes = self.flight.modes
        k = modes.index("MISSION") if "MISSION" in modes else -1
        if k < 0 or avoid_mode not in modes[k:] or "MISSION" not in modes[modes.index(avoid_mode, k) :]:
            return False
        closest: dict[int, float] = {}
        last: dict[int, tuple[float, int]] = {}
        for h, v, level, icao in self._separations():
            r = math.hypot(h, v)
            closest[icao] = min(closest.get(icao, math.inf), r)
            last[icao] = (r, level)
        return bool(last) and all(lv == 0 and r > closest[i] for i, (r, lv) in last.items())

    # ------------------------------------------------------------------ judging
    def cpa(self) -> tuple[float, float, int] | None:
        """Closest approach to any ADS-B track (horizontal m, vertical m, envelope level), each report
        against the vehicle's position at that moment (the last one before it)."""
        best: tuple[float, float, int] | None = None
        for h, v, level, _ in self._separations():
            if best is None or math.hypot(h, v) < math.hypot(best[0], best[1]):
                best = (h, v, level)
        return best

    def _separations(self) -> list[tuple[float, float, int, int]]:
        """(horizontal m, vertical m, envelope level, ICAO address) of each ADS-B report, against the
        vehicle's last position before it; worked out once per report (a report's position is known
        when it arrives), so that ``--until-resumed`` can ask often."""
        pos, traffic, seps = self.flight.positions, self.flight.traffic, self._seps
        if not pos:
            return seps
        times = np.array([t for t, _ in pos])
        for t, a in traffic[self._seps_done :]:
            k = int(np.searchsorted(times, t, side="right")) - 1
            if k >= 0:
                p = pos[k][1]
                h = float(geodesic_distance_m(p.latitude_deg, p.longitude_deg, a.latitude_deg, a.longitude_deg))
                v = a.absolute_altitude_m - p.absolute_altitude_m
                level = int(self.configuration.envelope.levels(np.array([h]), np.array([v]))[0])
                seps.append((h, v, level, a.icao_address))
        self._seps_done = len(traffic)
        return seps

    def outside(self, envelope: str) -> Check:
        c = self.cpa()
        if c is None:
            return Check(False, "no ADS-B traffic reported")
        h, v, level = c
        inside = level >= LEVELS.index(envelope)
        return Check(not inside, f"CPA {h:.0f} m / {abs(v):.0f} m ({'inside' if inside else 'outside'} {envelope})")

    def manoeuvre(self, label: str, *, avoid_mode: str = "OFFBOARD") -> Check:
        """The CAS announced ``label`` and the modes show the vehicle leave the mission for it and come
        back (MAVSDK shows ArduPilot's GUIDED and PX4's OFFBOARD both as OFFBOARD)."""
        said = any(t.startswith(f"UAM-CAS: {label}") for t in self.flight.cas_texts)
        modes = self.flight.modes
        k = modes.index("MISSION") if "MISSION" in modes else -1
        back = k >= 0 and avoid_mode in modes[k:] and "MISSION" in modes[modes.index(avoid_mode, k) :]
        trail = ">".join(modes)
        heard = "seen" if said else f"NOT announced{self._link_losses()}"
        return Check(said and back, f"{label} {heard} ({trail})")

    @staticmethod
    def _link_losses() -> str:
        """A STATUSTEXT is sent once: when it is missing, say whether this link's socket lost datagrams
        (a GCS starved of the processor while the autopilot streams at a SITL's speed-up)."""
        drops = own_udp_drops()
        return f" (the GCS link's socket dropped {drops} datagrams)" if drops else ""

    def mission_completed(self) -> Check:
        p = self.flight.progress
        total = (p.total if p is not None and p.total > 0 else 0) or self.flight.mission_total
        done = p is not None and total > 0 and p.current >= total - 1
        if self.args.until_resumed and not self.flight.landed:
            return Check(True, f"mission item {p.current if p else '?'}/{total or '?'} at the resume", judged=False)
        return Check(done, f"mission item {p.current if p else '?'}/{total or '?'}")

    def landed_at(self, vertiport: str, within_m: float) -> Check:
        if self.args.until_resumed and not self.flight.landed:
            return Check(True, f"landing at {vertiport}", judged=False)
        p = self.flight.landed_position
        if not self.flight.landed or p is None:
            return Check(False, "not landed")
        v = self.islands.geography.vertiports[vertiport]
        d = float(geodesic_distance_m(v.lat_deg, v.lon_deg, p.latitude_deg, p.longitude_deg))
        return Check(d <= within_m, f"landed {d:.0f} m from {vertiport}")


def _item(seq: int, it: Any) -> MissionItem:
    return MissionItem(seq, FRAME_GLOBAL_RELATIVE_ALT_INT, it.command, int(seq == 0), 1, 0.0, 0.0, 0.0, math.nan,
                       round(it.lat_deg * 1e7), round(it.lon_deg * 1e7), float(it.alt_m), 0)  # fmt: skip


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--connect", default="udpin://0.0.0.0:14540", help="MAVSDK connection URL of the vehicle")
    p.add_argument("--config", default="multicopter", help="the vehicle's configuration (its envelopes)")
    p.add_argument("--connect-timeout", type=float, default=30.0)
    p.add_argument("--timeout", type=float, default=600.0, help="wall seconds for the whole flight")
    p.add_argument("--watch", action="store_true",
                   help="do not start the flight, only judge it: the daemon departs by itself (--depart-at) "
                        "or another ground station starts it")  # fmt: skip
    p.add_argument("--until-resumed", action="store_true",
                   help="end once the CAS has handed the vehicle back to its mission and the traffic is behind "
                        "it; the mission's completion and the landing are then not judged (and the line says "
                        "so): the second half of a flight, for a CI that has no time for it")  # fmt: skip
    return p


def verdict(name: str, checks: Iterable[Check]) -> int:
    """Print one line and give the exit code: 0 when every check holds."""
    checks = list(checks)
    ok = all(c.ok for c in checks if c.judged)

    def said(c: Check) -> str:
        return f"{c.text} not judged" if not c.judged else ("" if c.ok else "NOT ") + c.text

    print(f"{'PASS' if ok else 'FAIL'} {name}: " + "; ".join(said(c) for c in checks))
    sys.stdout.flush()
    return 0 if ok else 1
