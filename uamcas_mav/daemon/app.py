"""``uamcas daemon``: the companion that runs UAM-CAS beside the autopilot (docs/daemon.md).

A thin adapter around the pure core, and its composition root: ``run`` owns every resource in one
exit stack, ``step`` orders a CAS step, and what each part returns is routed here. The parts, one
concern each (docs/architecture.md, "The daemon's parts"): ``pacing`` (lockstep or free-running),
``intake`` (what reaches which part), ``autopilot`` (the lock-on, the link watch), ``impostors``,
``flights``, ``commander`` (authority -> handler -> command tracker), ``output`` (everything said),
``health``. MAVLink in (own state, tracks), engine steps on the autopilot's clock, commands out through
the flight stack's handler, each confirmed by its COMMAND_ACK.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import time
from collections import Counter
from contextlib import AsyncExitStack
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.core.airborne import AirborneEngine, StepResult
from uamcas_mav.core.ground import DepartureCheck
from uamcas_mav.core.phases import Phase
from uamcas_mav.daemon import health, hugepages
from uamcas_mav.daemon.autopilot import AutopilotSession
from uamcas_mav.daemon.clock import AutopilotClock
from uamcas_mav.daemon.commander import Commander
from uamcas_mav.daemon.flight import FlightPhase, Trigger
from uamcas_mav.daemon.flights import Flights
from uamcas_mav.daemon.health import Health
from uamcas_mav.daemon.impostors import IMPOSTOR_ALERTS_PER_MIN, ImpostorGuard
from uamcas_mav.daemon.inputs import OwnTracker, TrackCollector
from uamcas_mav.daemon.intake import MISSION_PROTOCOL, Intake
from uamcas_mav.daemon.mission_client import MissionClient
from uamcas_mav.daemon.output import Output
from uamcas_mav.daemon.pacing import FreeRunning, Lockstep, Pacing
from uamcas_mav.daemon.params import ParamReader
from uamcas_mav.daemon.pauses import GcPauses
from uamcas_mav.daemon.stacks import StackHandler
from uamcas_mav.daemon.streams import StreamManager
from uamcas_mav.daemon.tlog import TlogWriter
from uamcas_mav.islands import Islands
from uamcas_mav.mavlink.codec import Codec, Row
from uamcas_mav.mavlink.endpoint import Endpoint
from uamcas_mav.mavlink.link import Link, open_link
from uamcas_mav.mavlink.peer import SENSOR, autopilot_rule
from uamcas_mav.mavlink.signing import Signing
from uamcas_mav.mavlink.udp import UdpLink
from uamcas_mav.mqtt.publisher import MqttPublisher
from uamcas_mav.status_file import write_status

M = mavlink
COMPONENT = M.MAV_COMP_ID_OBSTACLE_AVOIDANCE
MASTER_LINK_ID, TRAFFIC_LINK_ID = 0, 1  # the signature's link ids of the daemon's two links
_log = logging.getLogger("uamcas.daemon")
#: The engine's phases whose judgement reads the course to the rejoin point (clear of conflict, judged
#: from the resumed flight: AirborneEngine._threat_after_resume)
RESUME_JUDGED = (Phase.TACTICAL, Phase.RECOVERING)
NO_AUTOPILOT_SAY_S = 3.0  # free-running: no autopilot HEARTBEAT this long after start, and the daemon says so
WAITING_SAY_S = 30.0  # and again this often while it waits, when what came instead has changed
F = FlightPhase
T = Trigger
LISTENING = "listening on"  # logged once the link is up: `uamcas run` waits for it


ADSB_ID = M.MAVLINK_MSG_ID_ADSB_VEHICLE
#: decoded as rows on UDP links (``Codec.decode``): the one message that comes by the thousand a second
ADSB_ROWS = frozenset({ADSB_ID})


async def _cancel(tasks: list[asyncio.Task[None]]) -> None:
    for t in tasks:
        t.cancel()
    for t in tasks:
        with contextlib.suppress(asyncio.CancelledError):
            await t


class Daemon:
    def __init__(
        self,
        islands: Islands,
        configuration: str,
        master: Endpoint,
        *,
        departure_s: float | None = None,
        routes: tuple[str, str] = ("route1", "route2"),
        log_dir: Path | None = None,
        lockstep: bool = False,
        mqtt_url: str | None = None,
        mqtt_ca: Path | None = None,
        mqtt_password: str | None = None,
        vehicle_id: str = "sys1",
        traffic: Endpoint | None = None,
        status_file: Path | None = None,
        signing: Signing | None = None,
        sensor_range_m: float | None = None,
        busy_wait: bool = False,
    ) -> None:
        self.islands = islands
        self.busy_wait = busy_wait  # the master link polls instead of sleeping (a lockstep pair, or the latency)
        self.sensor_range_m = sensor_range_m
        self.signing = signing
        self.status_file = status_file
        self.configuration = configuration
        geo = islands.geography
        self.frame = geo.frame
        self.codec = Codec(1, COMPONENT)
        if signing is not None:
            self.codec.use_signing(signing, MASTER_LINK_ID, time.time())
        self.master = master
        self.traffic_endpoint = traffic
        self.pacing: Pacing = Lockstep() if lockstep else FreeRunning()
        self.engine = AirborneEngine(islands, configuration, sensor_range_m=sensor_range_m)
        ground = [(x, y, v.elevation_amsl_m - geo.frame.origin_alt_amsl_m)
                  for (x, y), v in zip(geo.vertiport_xy_m, geo.vertiports.values(), strict=True)]  # fmt: skip
        self.own = OwnTracker(geo.frame, vertiports_m=np.array(ground))
        self.tracks = TrackCollector(geo.frame)
        self.streams = StreamManager(self.codec.mav)
        self.params = ParamReader(self.codec.mav)
        self.clock = AutopilotClock()
        self.missions = MissionClient(self.codec.mav)
        decel = islands.configurations[configuration].decel_m_s2
        self.session = AutopilotSession(self.codec, self.frame, decel, self.streams, self.params, self.missions)
        self.log_dir = log_dir
        self.tlog: TlogWriter | None = None  # opened by run(), as the events file and the MQTT publisher
        self.mqtt: MqttPublisher | None = None
        self._mqtt_options = (mqtt_url, vehicle_id, mqtt_ca, mqtt_password)
        self.link: Link | None = None
        self.cpu0: float | None = None  # process CPU time when the link opened
        self.traffic_link: Link | None = None
        self.traffic_codec: Codec | None = None
        self.impostors = ImpostorGuard()
        self._last_heartbeat_s = -math.inf
        self._step_pending = False
        self.stats: Counter[str] = Counter()
        self.gc = GcPauses()  # timed from the link's opening (start-up's collections are no decision's)
        self.out = Output(self.codec.mav, at_once=not lockstep, stats=self.stats)
        self.intake = Intake(self.stats, lambda: self.session.system, self.streams.seen, self.pacing.clock,
                             lambda msg, link: self.own.update(msg))  # fmt: skip
        self._register_handlers()
        self.commander = Commander(self.out, self.own, self.missions, self.frame, timer=self._timer, now=self._now,
                                   stats=self.stats)  # fmt: skip
        self.confirm = self.commander.confirm
        departure = DepartureCheck(islands, departure_s, routes) if departure_s is not None else None
        self.flights = Flights(self.out, self.own, self.missions, geo, departure, timer=self._timer, now=self._now,
                               phase=lambda: self.engine.phase.value, handler=lambda: self.handler,
                               on_new_flight=self._new_flight)  # fmt: skip
        self.flight = self.flights.phases
        self.health = Health(self.out, self.streams, self.params, islands.configurations[configuration])

    # ------------------------------------------------------------------ run
    async def run(self) -> None:
        """Every resource (the files, the publisher, the links, the tasks) in one exit stack: closed in the
        reverse order, stats.json written after the links (their kernel drops) and before the files."""
        async with AsyncExitStack() as stack:
            self._open_outputs(stack)
            # The links' pacing, lockstep or free-running: how long to poll, and whether the wall clock
            # ends a burst (lockstep: the sim's steps, never the wall's)
            poll_s, burst_s = self.pacing.poll_s(self.busy_wait), self.pacing.burst_s
            # the peer is earned by the lock-on's own test (and, locked, by the vehicle's system)
            rule = autopilot_rule(lambda: self.session.system)
            master = open_link(self.master, self.codec, self.intake.message, "master", busy_wait_s=poll_s,
                               peer_rule=rule)  # fmt: skip
            link = await stack.enter_async_context(master)
            self.link = self.out.link = link
            if self.tlog is not None:
                link.tap = self.tlog.write
            link.on_burst = self._burst
            if isinstance(link, UdpLink):
                link.burst_s = burst_s
                link.on_foreign = self._foreign
                link.take_rows(ADSB_ROWS, self._on_adsb_row)
            if self.traffic_endpoint is not None:
                self.traffic_codec = codec = Codec(1, COMPONENT)
                if self.signing is not None:
                    codec.use_signing(self.signing, TRAFFIC_LINK_ID, time.time())
                traffic = open_link(self.traffic_endpoint, codec, self._on_traffic, "traffic", peer_rule=SENSOR)
                self.traffic_link = await stack.enter_async_context(traffic)
                traffic.on_burst = self._burst
                if isinstance(traffic, UdpLink):
                    traffic.burst_s = burst_s
                    traffic.take_rows(ADSB_ROWS, self._on_traffic_row)
            self.cpu0 = time.process_time()  # the CPU it takes to run, start-up and imports aside
            self.gc.install()
            pacing = self.pacing.name
            polling = f", busy-waiting {poll_s * 1000:.0f} ms after each datagram" if poll_s else ""
            _log.info("%s %s (%s%s)", LISTENING, self.master, pacing, polling)
            if self.flights.departure is None:
                _log.info("no departure set: a flight started in the mission mode is acquired at take-off; "
                          "pass --depart-at S for the daemon to start one")  # fmt: skip
            tasks = [asyncio.create_task(self._housekeeping(), name="housekeeping")]
            if self.mqtt is not None:
                tasks.append(asyncio.create_task(self.mqtt.run(), name="mqtt"))
            stack.push_async_callback(_cancel, tasks)
            await asyncio.Event().wait()

    @property
    def handler(self) -> StackHandler | None:
        """The autopilot's flight-stack handler, once locked on (``AutopilotSession``)."""
        return self.session.handler

    def _open_outputs(self, stack: contextlib.ExitStack | AsyncExitStack) -> None:
        log_dir = self.log_dir
        url, vehicle_id, ca_file, password = self._mqtt_options
        if log_dir is not None:
            log_dir.mkdir(parents=True, exist_ok=True)
        if url:
            outbox = log_dir / "mqtt-outbox.jsonl" if log_dir else None
            self.mqtt = self.out.mqtt = MqttPublisher(url, vehicle_id, outbox, ca_file=ca_file, password=password)
            stack.callback(self.mqtt.close)
        if log_dir is not None:
            self.tlog = TlogWriter(log_dir / "session.tlog")
            stack.callback(self.tlog.close)
            # events.jsonl, a line as each happens (tail -f; a kill -9 loses none)
            self.out.events_out = stack.enter_context((log_dir / "events.jsonl").open("w", buffering=1))
        stack.callback(self._write_stats)

    def _write_stats(self) -> None:
        self.gc.remove()
        if self.log_dir is not None:
            stats = {**self.counters(), "heap": hugepages.heap()}  # read once: /proc walks every mapping
            (self.log_dir / "stats.json").write_text(json.dumps(stats, indent=1, sort_keys=True) + "\n")

    def status(self) -> dict[str, Any]:
        return health.status(self)

    def counters(self) -> dict[str, Any]:
        return health.counters(self)

    async def _housekeeping(self) -> None:
        """Free-running, 1 Hz on the monotonic clock: own heartbeat, link watch, steps without input.
        (In lockstep all of this runs in ``step`` on sim time, so that a loaded machine cannot change a run.)"""
        started = time.monotonic()
        said_waiting, said_at = "", -1.0
        status_write: asyncio.Future[None] | None = None
        while True:
            await asyncio.sleep(1.0)
            if self.status_file is not None:
                # In a thread: a rename over the old file waits for the disk (ext4 writes the new one out
                # first), and a disk busy with another process's writes held the loop for a second
                if status_write is not None and status_write.done() and status_write.exception() is not None:
                    self.stats["status_file_errors"] += 1
                    if self.stats["status_file_errors"] == 1:
                        _log.error("--status-file %s: %s", self.status_file, status_write.exception())
                if status_write is None or status_write.done():
                    status_write = asyncio.ensure_future(asyncio.to_thread(write_status, self.status_file,
                                                                           self.status()))  # fmt: skip
                else:
                    self.stats["status_file_busy"] += 1
            self._strangers()
            if self.pacing.housekeeping_in_step:
                continue
            waited = time.monotonic() - started
            if self.handler is None and waited >= NO_AUTOPILOT_SAY_S and (waited >= said_at + WAITING_SAY_S or
                                                                           said_at < 0):  # fmt: skip
                why = self.session.why_waiting(self.link)  # and what came instead (again if it changed)
                if why != said_waiting:
                    said_waiting, said_at = why, waited
                    _log.warning("no autopilot HEARTBEAT on %s after %.0f s: waiting for one (%s)", self.master,
                                 waited, why)  # fmt: skip
            self._heartbeat_out()
            if self.session.watch.poll(time.monotonic()):
                self._link_lost()
            self._check_own_state()
            self.out.flush()
            if self.session.watch.up:
                self._want_step()
                self._burst()

    def _strangers(self) -> None:
        """Addresses that sent to a udpin link and did not earn its peer (``mavlink/peer.py``): a SECURITY
        alert, once a minute a link at most, in the log, the events, on MQTT and (a peer to tell) STATUSTEXT."""
        now = time.monotonic()
        for link, name in ((self.link, "the autopilot link"), (self.traffic_link, "the traffic input")):
            if not isinstance(link, UdpLink):
                continue
            text = link.gate.alert(link.peer, now)
            if text is None:
                continue
            self.stats["stranger_alerts"] += 1
            text = f"{name}: {text}: refused"
            _log.warning("SECURITY %s", text)
            self.out.event(self._now(), self.engine.phase.value, "stranger", None, text)
            self.out.statustext(M.MAV_SEVERITY_CRITICAL, f"UAM-CAS: {text}")
            self.out.publish("alert", self._now(), {"level": "SECURITY", "reason": text, "track": None})
            self.out.flush_free()

    def _foreign(self, data: bytes, addr: tuple[str, int]) -> None:
        """A datagram from an address that is not the autopilot's, dropped by the link: a HEARTBEAT in it
        that claims the autopilot's ids is an alert (``daemon/impostors.py``), never a takeover."""
        if self.session.system is None:
            return
        looked = self.impostors.look(data, addr, time.monotonic(), self.session.system)
        if looked.began_holding:
            _log.warning("impostor HEARTBEATs from more addresses: alerts held (at most %d a minute, "
                         "counted in impostor_alerts_held)", IMPOSTOR_ALERTS_PER_MIN)  # fmt: skip
        for text in looked.alerts:
            _log.warning("%s (the autopilot is %s)", text, self.link.peer if self.link is not None else "?")
            self.out.event(self._now(), self.engine.phase.value, "impostor", None, text)
            self.out.statustext(M.MAV_SEVERITY_CRITICAL, f"UAM-CAS: {text}")
            self.out.publish("alert", self._now(), {"level": "SECURITY", "reason": text, "track": None})
            self.out.flush_free()

    def _heartbeat_out(self) -> None:
        self.out.send(self.session.own_heartbeat(self.traffic_codec, self.signing is not None))
        self.out.flush_free()

    # ------------------------------------------------------------------ input
    def _on_adsb_row(self, row: Row, link: Link) -> None:
        """An ADSB_VEHICLE as a ``Row`` (the master link's, by the thousand a second): as ``_on_adsb``."""
        if self.intake.admitted("ADSB_VEHICLE", row[1], row[2]):
            self.streams.seen(ADSB_ID, self._timer())
            self.tracks.add_wire(row[3], self._now(), "autopilot")
            self._want_step()

    def _register_handlers(self) -> None:
        """The autopilot link's messages, by type, to the part that takes them (the rest: own state)."""
        reg = self.intake.register
        reg(("ADSB_VEHICLE",), self._on_adsb)
        reg(("GLOBAL_POSITION_INT",), self._on_position)
        reg(("HEARTBEAT",), self._on_heartbeat)
        reg(("TIMESYNC",), self._on_timesync)
        reg(MISSION_PROTOCOL, self._on_mission)
        reg(("COMMAND_ACK",), self._on_ack)
        reg(("PARAM_VALUE",), self._on_param)

    def _on_adsb(self, msg: Any, link: Link) -> None:
        self.tracks.add(msg, self.clock.t_s if self.clock.valid else 0.0, "autopilot")
        self._want_step()

    def _on_position(self, msg: Any, link: Link) -> None:
        verdict = self.clock.observe(msg.time_boot_ms / 1000.0, time.monotonic())
        if verdict == "implausible":  # its position is as little to be trusted as its time
            self.stats["own_state_implausible_time"] += 1
            return
        self.own.update(msg)
        if verdict == "rebooted":
            self._rebooted()
        self._want_step()

    def _on_heartbeat(self, msg: Any, link: Link) -> None:
        if msg.autopilot != M.MAV_AUTOPILOT_INVALID and msg.get_srcComponent() == M.MAV_COMP_ID_AUTOPILOT1:
            self._autopilot_heartbeat(msg)

    def _on_timesync(self, msg: Any, link: Link) -> None:
        if isinstance(self.pacing, Lockstep) and msg.tc1 == 0 and msg.get_srcComponent() == 1:
            self.pacing.t_s = msg.ts1 / 1e9
            self.step(msg.ts1 / 1e9)
            link.cork()  # the step's commands and announcements and the answer: one datagram
            self.out.flush()
            link.send(self.codec.mav.timesync_encode(1 + self.stats["steps"], msg.ts1))  # step handled
            link.uncork()

    def _on_mission(self, msg: Any, link: Link) -> None:
        replies, done = self.missions.handle(msg, self._timer())
        for r in replies:
            self.out.send(r)
        if self.flights.mission_done(done):
            self.commander.route_uploaded()
        self.out.flush_free()

    def _on_ack(self, msg: Any, link: Link) -> None:
        if msg.target_component in (0, COMPONENT):
            ours, out = self.streams.on_ack(int(msg.command), int(msg.result), self._timer())
            for r in out:
                self.out.send(r)
            if not ours:
                outcome = self.confirm.on_ack(int(msg.command), int(msg.result), self._timer())
                self.commander.outcome(outcome, self.engine.phase.value)
            self.out.flush_free()

    def _on_param(self, msg: Any, link: Link) -> None:
        if self.params.on_value(msg):
            self._check_limits()
            self.out.flush_free()

    def _on_traffic(self, msg: Any, link: Link) -> None:
        """The second input (``--traffic``): a detection sensor wired to the companion directly."""
        if msg.get_type() != "ADSB_VEHICLE":
            self.stats["traffic_ignored"] += 1
            return
        self.tracks.add(msg, self.clock.t_s if self.clock.valid else 0.0, "traffic")
        self._want_step()

    def _on_traffic_row(self, row: Row, link: Link) -> None:
        self.tracks.add_wire(row[3], self._now(), "traffic")
        self._want_step()

    def _now(self) -> float:
        return self.clock.t_s if self.clock.valid else 0.0

    def _timer(self) -> float:
        """The clock of command, stream and mission time-outs and of link loss (``daemon/pacing.py``)."""
        return self.pacing.clock()

    def _autopilot_heartbeat(self, msg: Any) -> None:
        heard = self.session.heard(msg, self._timer())
        if heard.other_system:
            self.stats["other_autopilot"] += 1
            return
        handler = self.handler
        assert handler is not None
        if heard.locked:  # the first: ask for what the daemon needs
            self.commander.attach(handler)
            _log.info("autopilot: %s (system %d, MAV_TYPE %d)", handler.name, self.session.system, msg.type)
            self.out.event(self._now(), self.engine.phase.value, f"autopilot {handler.name}", None)
            for r in self.session.requests(self._timer(), params=True):
                self.out.send(r)
            self.out.flush_free()
        if heard.outage_s is not None:
            self._link_restored(heard.outage_s)
        if int(msg.custom_mode) != self.own.mode:
            self.out.event(self._now(), self.engine.phase.value, f"mode {handler.mode_name(int(msg.custom_mode))}",
                           None, "armed" if msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED else "disarmed")  # fmt: skip
        self.own.update(msg)
        if self.flight.in_charge:
            handover = self.commander.observe(int(msg.custom_mode), not self.own.on_ground)
            if handover is not None:
                self._handover(handover.commanding, handover.reason)

    def _request_streams(self) -> None:
        for r in self.session.requests(self._timer(), params=False):
            self.out.send(r)

    def _want_step(self) -> None:
        """Free-running: new input; the step runs once the link has handed over its whole burst."""
        self._step_pending = self.pacing.steps_per_burst

    def _burst(self) -> None:
        if not self._step_pending:
            return
        self._step_pending = False
        if self.clock.valid:
            self.step(self.clock.t_s)
        self.out.flush()

    # ------------------------------------------------------------------ link events
    def _link_lost(self) -> None:
        self.stats["link_lost"] += 1
        _log.warning("link lost: no autopilot heartbeat for %.0f s", self.session.watch.timeout_s)
        if self.link is not None:
            self.link.release_peer()  # udpin: earned again by the same test (a rebooted autopilot's new port)
        self.out.event(self._now(), self.engine.phase.value, "link lost", None, "no autopilot heartbeat for 3 s")
        self.out.publish("link", self._now(), {"event": "lost", "outage_s": None})

    def _link_restored(self, outage_s: float) -> None:
        self.stats["link_restored"] += 1
        _log.warning("link restored after %.1f s", outage_s)
        self.out.event(self._now(), self.engine.phase.value, "link restored", None, f"after {outage_s:.1f} s")
        self.out.publish("link", self._now(), {"event": "restored", "outage_s": round(outage_s, 1)})
        self.out.statustext(M.MAV_SEVERITY_WARNING, f"UAM-CAS: link restored after {outage_s:.0f} s")
        self._request_streams()  # a reconnected port (TCP) or a rebooted radio may have forgotten them
        if not self.missions.items and self.flight.in_charge:
            for r in self.missions.download(self._timer()):
                self.out.send(r)
        self.out.flush_free()

    def _rebooted(self) -> None:
        """The autopilot's clock went back: it rebooted. The engine starts again on the new clock."""
        self.stats["autopilot_reboots"] += 1
        self.engine = AirborneEngine(self.islands, self.configuration, sensor_range_m=self.sensor_range_m)
        self.confirm.cancel()
        self.flights.fire(T.REBOOTED, "autopilot rebooted")
        self.out.event(self._now(), "clear", "autopilot rebooted", None, "engine restarted on the new clock")
        self.out.publish("link", self._now(), {"event": "reboot", "outage_s": None})
        self._request_streams()

    def _new_flight(self) -> None:
        """A flight acquired at take-off (``Flights``): the engine and the authority afresh."""
        self.engine = AirborneEngine(self.islands, self.configuration, sensor_range_m=self.sensor_range_m)
        self.commander.new_flight()

    def _handover(self, commanding: bool, reason: str) -> None:
        now = self._now()
        if not commanding:
            self.confirm.cancel()
        self.out.event(
            now, self.engine.phase.value, "UAM-CAS commanding" if commanding else "pilot has control", None, reason
        )
        self.out.statustext(M.MAV_SEVERITY_WARNING if commanding else M.MAV_SEVERITY_CRITICAL, f"UAM-CAS: {reason}")
        self.out.publish("authority", now, {"commanding": commanding, "reason": reason})

    # ------------------------------------------------------------------ one CAS step
    def step(self, now_s: float) -> None:
        self.stats["steps"] += 1
        if self.pacing.housekeeping_in_step and now_s - self._last_heartbeat_s >= 1.0:
            self._last_heartbeat_s = now_s
            self._heartbeat_out()
        resend, failure = self.confirm.poll(self._timer())
        for r in resend:
            self.out.send(r)
        self.commander.outcome(failure, self.engine.phase.value)
        replies, note = self.missions.poll(self._timer())
        for r in replies:
            self.out.send(r)
        if note:
            self.out.event(now_s, self.engine.phase.value, "mission transfer failed", None, note)
            self.out.statustext(M.MAV_SEVERITY_ERROR, f"UAM-CAS: {note}")
        for r in self.streams.poll(self._timer()) + self.params.poll(self._timer()):
            self.out.send(r)
        self._check_limits()  # once, when every parameter has been answered or given up
        if self.pacing.housekeeping_in_step:
            if self.session.watch.poll(self._timer()):
                self._link_lost()
            self._check_own_state()
        batch = self.tracks.take()
        if self.flight.phase is F.WAITING and not self.flights.acquire(now_s):
            return
        self.commander.step_begins()
        if self.engine.phase in RESUME_JUDGED:
            self.commander.update_resume_course()
        if self.flights.edges(now_s) is T.TOUCHED_DOWN:
            self.confirm.cancel()
        departure = self.flights.departure
        if self.flight.phase is F.DEPARTURE and departure is not None and not departure.done:
            decision = departure.step(now_s, batch)
            if decision is not None:
                self.flights.ground(decision.decision, now_s)
            return
        self.commander.start_when_ready(now_s)
        own = self.own.state()
        if not math.isfinite(own.t_s) or own.t_s > now_s:
            return
        result = self.engine.step(now_s, own, batch)
        in_charge = self.flight.in_charge
        commanded = [m for m in result.manoeuvres if self.commander.may_command(m, in_charge)]
        for m in commanded:  # the commands first: they are what is urgent
            self.commander.command(m, now_s)
        self.out.flush_free()  # free-running: they leave now, before anything is logged or announced
        self.out.phase_changes(result.phase_changes)
        for m in result.manoeuvres:
            if m not in commanded:
                # what is only recorded: Continue, or advice while not in command
                self.commander.fly(m, now_s, self.engine.phase.value, self.flight.phase.value, in_charge)
        self.out.alerts(result.alerts)  # the step's alerts (STATUSTEXT, MQTT) and COLLISION reports
        moving = self.confirm.busy or result.phase.value not in ("detect", "clear")
        self.out.collisions(self.engine.threats(), now_s, moving)
        self.commander.divert_landing(now_s)
        self._periodic(now_s, result)

    # ------------------------------------------------------------------ flights
    # ------------------------------------------------------------------ health
    def _check_own_state(self) -> None:
        """No own state for OWN_STATE_TIMEOUT_S: the CAS cannot judge anything, and says so (never silent)."""
        if self.handler is not None:
            self.health.own_state(self._timer(), self._now(), self.engine.phase.value, self.session.watch.up)

    def _check_limits(self) -> None:
        self.health.vehicle_limits(self.handler, self._now(), self.engine.phase.value)

    def _periodic(self, now_s: float, result: StepResult) -> None:
        assert self.handler is not None
        self.commander.setpoints(now_s, self.flight.in_charge)
        if self.out.state_due(now_s):
            mode = self.handler.mode_name(self.own.mode)
            self.out.state(now_s, result, self.own, self.frame, mode, self.engine.threats())
