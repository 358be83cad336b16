"""``uamcas daemon``: the companion that runs UAM-CAS beside the autopilot.

This first version flies in step with the built-in SITL's lockstep: every TIMESYNC request from
the autopilot (its sim time) is one CAS step — ground check or airborne engine — after which the
daemon sends its commands and reports and only then answers the TIMESYNC, so the SITL's next step
sees them. Everything it sends goes out that way, replies to the autopilot included, so that a
run repeats exactly. Own HEARTBEAT as component 196 (MAV_COMP_ID_OBSTACLE_AVOIDANCE); STATUSTEXT for
alerts and decisions; COLLISION for each threat at 1 Hz while it lasts.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
from collections import Counter
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.core.airborne import AirborneEngine, StepResult
from uamcas_mav.core.ground import DepartureCheck
from uamcas_mav.core.outputs import AlertLevel, DepartOnRoute, DivertTo, Manoeuvre, Postpone
from uamcas_mav.daemon.handler import ArduPilotHandler
from uamcas_mav.daemon.inputs import OwnTracker, TrackCollector
from uamcas_mav.geo.frame import geodesic_bearing_rad, geodesic_distance_m
from uamcas_mav.islands import Islands
from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.endpoint import Endpoint
from uamcas_mav.mavlink.route_mission import RouteItem, item_message, route_mission
from uamcas_mav.mavlink.udp import UdpLink

M = mavlink
COMPONENT = M.MAV_COMP_ID_OBSTACLE_AVOIDANCE
_log = logging.getLogger("uamcas.daemon")
SEVERITY = {
    AlertLevel.INFO: M.MAV_SEVERITY_INFO,
    AlertLevel.CAUTION: M.MAV_SEVERITY_WARNING,
    AlertLevel.WARNING: M.MAV_SEVERITY_CRITICAL,
    AlertLevel.COLLISION: M.MAV_SEVERITY_EMERGENCY,
    AlertLevel.DEGRADED: M.MAV_SEVERITY_ERROR,
}
ARRIVED_M = 30.0
LISTENING = "listening on"  # logged once the link is up: `uamcas run` waits for it


class Daemon:
    def __init__(
        self,
        islands: Islands,
        configuration: str,
        master: Endpoint,
        *,
        departure_s: float | None = None,
        routes: tuple[str, str] = ("route1", "route2"),
        event_log: Path | None = None,
    ) -> None:
        self.islands = islands
        geo = islands.geography
        self.frame = geo.frame
        self.codec = Codec(1, COMPONENT)
        self.master = master
        self.engine = AirborneEngine(islands, configuration)
        self.departure = DepartureCheck(islands, departure_s, routes) if departure_s is not None else None
        self.own = OwnTracker(geo.frame)
        self.tracks = TrackCollector(geo.frame)
        self.handler = ArduPilotHandler(self.codec.mav, geo.frame, islands.configurations[configuration].winged)
        self.mission: list[RouteItem] = []
        self._mission_sent = False
        self._diverting: DivertTo | None = None
        self._landing_commanded = False
        self._last_collision_report = -math.inf
        self.link: UdpLink | None = None
        self._outbox: list[Any] = []
        self.stats: Counter[str] = Counter()
        self.events: list[dict[str, Any]] = []
        self._event_log = event_log

    # ------------------------------------------------------------------ run
    async def run(self) -> None:
        async with UdpLink(self.master, self.codec, self._on_message, "master") as link:
            self.link = link
            _log.info("%s %s", LISTENING, self.master)
            try:
                await asyncio.Event().wait()  # everything happens in _on_message, paced by the autopilot
            finally:
                self._write_events()

    def _write_events(self) -> None:
        if self._event_log is not None:
            self._event_log.write_text("".join(json.dumps(e) + "\n" for e in self.events))

    def _send(self, msg: Any) -> None:
        """Queue a message; the queue goes out at the next step, before the lockstep answer.

        Sending straight from a reply to the autopilot (a mission item, say) would let the wall
        clock decide which sim step the autopilot handles it in: the same run would not repeat.
        """
        self._outbox.append(msg)

    def _event(self, t_s: float, phase: str, action: str, track: int | None, detail: str = "", **extra: Any) -> None:
        self.events.append(
            {"t_s": round(t_s, 3), "phase": phase, "action": action, "track": track, "detail": detail, **extra}
        )
        _log.info("t=%.1f %s %s %s", t_s, phase, action, detail)

    def _on_message(self, msg: Any, link: UdpLink) -> None:
        t = msg.get_type()
        if msg.get_srcSystem() != 1:
            return
        if t == "ADSB_VEHICLE":
            self.tracks.add(msg, self.own.t_s if math.isfinite(self.own.t_s) else 0.0)
        elif t == "TIMESYNC" and msg.tc1 == 0 and msg.get_srcComponent() == 1:
            self.step(msg.ts1 / 1e9)
            for out in self._outbox:
                link.send(out)
            self._outbox.clear()
            link.send(self.codec.mav.timesync_encode(1 + self.stats["steps"], msg.ts1))  # lockstep: step handled
        elif t == "MISSION_REQUEST_INT":
            self._send_item(msg.seq)
        elif t == "MISSION_ACK":
            self._mission_acked(msg)
        elif t == "COMMAND_ACK":
            self.stats[f"ack_{msg.result}"] += 1
            if msg.result != M.MAV_RESULT_ACCEPTED:
                self._event(
                    self.own.t_s, self.engine.phase.value, f"command {msg.command} rejected ({msg.result})", None
                )
        else:
            self.own.update(msg)

    # ------------------------------------------------------------------ one CAS step
    def step(self, now_s: float) -> None:
        self.stats["steps"] += 1
        batch = self.tracks.take()
        self._update_resume_course()
        if self.departure is not None and not self.departure.done:
            decision = self.departure.step(now_s, batch)
            if decision is not None:
                self._ground(decision.decision, now_s)
            return
        own = self.own.state()
        if not math.isfinite(own.t_s) or own.t_s > now_s:
            return
        result = self.engine.step(now_s, own, batch)
        self._report(result, now_s)
        for m in result.manoeuvres:
            self._fly(m, now_s)
        self._divert_landing(now_s)

    def _ground(self, decision: Manoeuvre, now_s: float) -> None:
        extra = (
            {"route": decision.route, "ground_delay_s": decision.ground_delay_s}
            if isinstance(decision, DepartOnRoute)
            else {}
        )
        self._event(now_s, "ground", decision.describe(), decision.track_id, decision.reason, **extra)
        self._statustext(M.MAV_SEVERITY_NOTICE, f"UAM-CAS: {decision.describe()}")
        if isinstance(decision, DepartOnRoute):
            self._upload_route(decision.route)
        elif isinstance(decision, Postpone):
            self._statustext(M.MAV_SEVERITY_WARNING, "UAM-CAS: flight postponed, activity has not cleared")

    def _fly(self, m: Manoeuvre, now_s: float) -> None:
        commands = self.handler.commands(m, self.own)
        for c in commands:
            self._send(c.msg)
        if isinstance(m, DivertTo):
            self._diverting = m
            self._landing_commanded = False
        self._event(now_s, self.engine.phase.value, m.describe(), m.track_id, m.reason)
        self._statustext(M.MAV_SEVERITY_WARNING, f"UAM-CAS: {m.describe()}"[:50])

    def _divert_landing(self, now_s: float) -> None:
        d = self._diverting
        if d is None or self._landing_commanded:
            return
        lat, lon, _ = self.frame.to_geodetic(self.own.x_m, self.own.y_m, self.own.z_m)
        if float(geodesic_distance_m(lat, lon, d.lat_deg, d.lon_deg)) < ARRIVED_M:
            self._landing_commanded = True
            self._send(self.handler.land_here().msg)
            self._event(now_s, "diverting", f"land at {d.vertiport}", None)

    def _report(self, result: StepResult, now_s: float) -> None:
        for ch in result.phase_changes:
            self._event(
                ch.t_s, ch.target.value, f"phase {ch.source.value} -> {ch.target.value}", ch.track_id, ch.reason
            )
        for a in result.alerts:
            self._statustext(SEVERITY[a.level], f"UAM-CAS {a.level.name}: {a.reason}"[:50])
        if result.driving_track is not None and now_s - self._last_collision_report >= 1.0:
            self._last_collision_report = now_s
            level = {"tactical": M.MAV_COLLISION_THREAT_LEVEL_LOW}.get(
                result.phase.value, M.MAV_COLLISION_THREAT_LEVEL_HIGH
            )
            self._send(
                self.codec.mav.collision_encode(
                    M.MAV_COLLISION_SRC_ADSB, result.driving_track, M.MAV_COLLISION_ACTION_REPORT, level, 0.0, 0.0, 0.0
                )
            )

    def _statustext(self, severity: int, text: str) -> None:
        self._send(self.codec.mav.statustext_encode(severity, text.encode()[:50]))

    # ------------------------------------------------------------------ the mission
    def _upload_route(self, route_name: str) -> None:
        self.mission = route_mission(self.islands.geography, route_name)
        self._send(self.codec.mav.mission_count_encode(1, 1, len(self.mission), 0))

    def _send_item(self, seq: int) -> None:
        if not 0 <= seq < len(self.mission):
            self.stats["bad_item_request"] += 1
            return
        self._send(item_message(self.codec.mav, seq, self.mission[seq]))

    def _mission_acked(self, msg: Any) -> None:
        if msg.type != M.MAV_MISSION_ACCEPTED or self._mission_sent or not self.mission:
            self.stats[f"mission_ack_{msg.type}"] += 1
            return
        self._mission_sent = True
        for c in (
            self.handler.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1),
            self.handler.command_long(M.MAV_CMD_MISSION_START, 0),
        ):
            self._send(c.msg)

    def _update_resume_course(self) -> None:
        """Course to the active mission waypoint: what the engine judges clear of conflict against."""
        if not self.mission or not math.isfinite(self.own.x_m):
            return
        seq = min(max(self.own.mission_seq, 1), len(self.mission) - 1)
        _, lat, lon, _ = self.mission[seq]
        la, lo, _ = self.frame.to_geodetic(self.own.x_m, self.own.y_m, 0.0)
        self.own.resume_course_rad = float(geodesic_bearing_rad(la, lo, lat, lon))
