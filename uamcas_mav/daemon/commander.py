"""Commanding the vehicle: the authority's gate, then the flight stack's handler, then the command
tracker — a manoeuvre commanded, advised or only recorded; each outcome reported as executed or failed
(an unanswered command escalated to the pilot); the departure's arming and mission start; the setpoints
PX4 OFFBOARD needs; the landing at a diversion's vertiport; the course to the rejoin point.

What it says goes to the daemon's ``Output``; what the vehicle reports it reads from ``OwnTracker``;
times come from the caller's clocks (``timer``: the pacing's clock of time-outs; ``now``: the
autopilot's). It calls no other part: the composition root (``daemon/app.py``) routes to it.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.core.outputs import Continue, DivertTo, Manoeuvre
from uamcas_mav.daemon.authority import Authority, Handover
from uamcas_mav.daemon.confirm import CommandTracker, Outcome
from uamcas_mav.daemon.inputs import OwnTracker
from uamcas_mav.daemon.mission_client import MissionClient
from uamcas_mav.daemon.output import Output
from uamcas_mav.daemon.stacks import StackHandler
from uamcas_mav.geo.frame import Frame, geodesic_bearing_point, geodesic_distance_m
from uamcas_mav.geo.polyline import first_ahead

M = mavlink
ARRIVED_M = 30.0  # a diversion's vertiport this close: land there
READY_WAIT_S = 120.0  # the longest the departure waits for the autopilot's pre-arm checks before arming
SETPOINT_PERIOD_S = 0.2  # PX4 OFFBOARD wants >= 2 Hz
MISSION_START = "mission start"  # starting the cleared route: confirmed like a manoeuvre
ARMING = "arming"  # before the mission start, confirmed first
ARM_RETRY_S = 2.0


class Commander:
    def __init__(
        self,
        out: Output,
        own: OwnTracker,
        missions: MissionClient,
        frame: Frame,
        *,
        timer: Callable[[], float],
        now: Callable[[], float],
        stats: Counter[str],
    ) -> None:
        self.out, self.own, self.missions, self.frame = out, own, missions, frame
        self._timer, self._now = timer, now
        self.stats = stats  # the daemon's: not_in_charge, advisory_only, arming_refused, mission_start_refused
        self.confirm = CommandTracker()
        self.handler: StackHandler | None = None  # known from the autopilot's first HEARTBEAT
        self.authority: Authority | None = None
        self._diverting: DivertTo | None = None
        self._landing_commanded = False
        self._last_setpoint_s = -math.inf
        self._start_pending_since: float | None = None  # route uploaded: arm and start once ready
        self._arm_retry_at = -math.inf
        self._mission_xy: tuple[list | None, np.ndarray] = (None, np.zeros((0, 2)))
        self._resume_fresh = False  # the rejoin point and course computed this step

    # ------------------------------------------------------------------ life cycle
    def attach(self, handler: StackHandler) -> None:
        """The autopilot is known (its first HEARTBEAT): its handler, and the authority over it."""
        self.handler = handler
        self.authority = Authority(handler)

    def new_flight(self) -> None:
        """A flight acquired at take-off: the authority afresh, no diversion."""
        assert self.handler is not None
        self.authority = Authority(self.handler)
        self._diverting, self._landing_commanded = None, False

    def observe(self, custom_mode: int, airborne: bool) -> Handover | None:
        """The autopilot's mode (its HEARTBEAT): a hand-over to or from the pilot, or None."""
        return None if self.authority is None else self.authority.observe(custom_mode, airborne)

    def route_uploaded(self) -> None:
        """The daemon's own route is on the vehicle: arm and start it once the pre-arm checks pass."""
        self._start_pending_since = self._timer()

    def step_begins(self) -> None:
        self._resume_fresh = False
        self.own.resume_course_rad = None  # this step's, or none: never a course from an older position

    # ------------------------------------------------------------------ manoeuvres
    def may_command(self, m: Manoeuvre, in_charge: bool) -> bool:
        """A manoeuvre ``fly`` would turn into commands (the rest it only records)."""
        may = self.authority is not None and self.authority.may_command
        return may and in_charge and not isinstance(m, Continue)

    def fly(self, m: Manoeuvre, now_s: float, phase: str, flight: str, in_charge: bool) -> None:
        """Record ``Continue``, advise while not in command, else command. ``phase``: the engine's;
        ``flight``: the daemon's flight phase."""
        label = m.describe()
        if isinstance(m, Continue):
            self.out.event(now_s, phase, label, m.track_id, m.reason, status="executed")
            return
        assert self.handler is not None and self.authority is not None
        if not in_charge:
            self.stats["not_in_charge"] += 1
            self.out.event(now_s, phase, label, m.track_id, f"no flight acquired ({flight})", status="advisory")
            return
        if not self.authority.may_command:
            self.stats["advisory_only"] += 1
            self.out.event(now_s, phase, label, m.track_id, self.authority.reason, status="advisory")
            self.out.statustext(M.MAV_SEVERITY_CRITICAL, f"UAM-CAS advises {label}")
            self.out.publish(
                "manoeuvre", now_s, {"action": label, "executed": False, "detail": "advisory: pilot has control",
                                     "track": m.track_id, "requested_t_s": now_s},
            )  # fmt: skip
            return
        self.command(m, now_s)

    def command(self, m: Manoeuvre, now_s: float) -> None:
        assert self.handler is not None and self.authority is not None
        if not self._resume_fresh:  # a parallel path is laid along the course to the rejoin point
            self.update_resume_course()
        commands = self.handler.commands(m, self.own)
        self.authority.requested(commands)
        for msg in self.confirm.submit(m.describe(), commands, self._timer(), m.track_id, m, now_s):
            self.out.send(msg)
        self._last_setpoint_s = now_s

    def outcome(self, o: Outcome | None, phase: str) -> None:
        """A command's outcome (its ACK, or none after the retries): reported as executed or failed.
        ``phase``: the engine's (the departure's own commands report ``ground``)."""
        if o is None or self._started_arming(o):
            return
        phase = "ground" if o.label in (MISSION_START, ARMING) else phase
        status = "executed" if o.executed else "failed"
        o = dataclasses.replace(o, t_s=self._now())  # reported on the autopilot's clock
        self.out.event(o.t_s, phase, o.label, o.track, o.detail, status=status, requested_t_s=round(o.requested_s, 3))
        self.out.publish(
            "manoeuvre", o.t_s, {"action": o.label, "executed": o.executed, "detail": o.detail, "track": o.track,
                                 "requested_t_s": o.requested_s},
        )  # fmt: skip
        if o.executed:
            assert self.authority is not None
            self.authority.executed(o.mode)
            self.out.statustext(M.MAV_SEVERITY_WARNING, f"UAM-CAS: {o.label}")
            if isinstance(o.item, DivertTo):
                self._diverting = o.item
                self._landing_commanded = False
        else:
            self.out.statustext(M.MAV_SEVERITY_CRITICAL, f"UAM-CAS FAILED {o.label}: pilot take over")
            self.out.publish("alert", o.t_s, {"level": "CRITICAL", "reason": f"{o.label} not executed: {o.detail}",
                                              "track": o.track})  # fmt: skip

    def divert_landing(self, now_s: float) -> None:
        d = self._diverting
        if d is None or self._landing_commanded or self.handler is None or self.confirm.busy:
            return
        if float(geodesic_distance_m(self.own.lat_deg, self.own.lon_deg, d.lat_deg, d.lon_deg)) < ARRIVED_M:
            self._landing_commanded = True
            commands = self.handler.land_here()
            assert self.authority is not None
            self.authority.requested(commands)
            for msg in self.confirm.submit(f"land at {d.vertiport}", commands, self._timer(), None, None, now_s):
                self.out.send(msg)

    def setpoints(self, now_s: float, in_charge: bool) -> None:
        """The handler's periodic setpoints (PX4 OFFBOARD's stream) while the CAS commands."""
        assert self.handler is not None
        may = self.authority is not None and self.authority.may_command and in_charge
        if now_s - self._last_setpoint_s >= SETPOINT_PERIOD_S and may:
            for msg in self.handler.periodic(self.own):
                self.out.send(msg)
            self._last_setpoint_s = now_s

    # ------------------------------------------------------------------ the departure
    def start_when_ready(self, now_s: float) -> None:
        """Arm the uploaded route's vehicle once the autopilot's pre-arm checks pass; MISSION_START follows
        the *confirmed* arming (``_started_arming``): ArduCopter takes a MISSION_START that arrives while
        disarmed as a mode change to AUTO, and a vehicle armed after that never takes off."""
        since = self._start_pending_since
        if since is None or self.handler is None or self.confirm.busy or self._timer() < self._arm_retry_at:
            return
        ready = self.own.prearm_ok is not False
        if not ready and self._timer() - since < READY_WAIT_S:
            return
        arm = [self.handler.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)]
        for msg in self.confirm.submit(ARMING, arm, self._timer(), None, None, now_s):
            self.out.send(msg)

    def _started_arming(self, o: Outcome) -> bool:
        """The departure's ARM and MISSION_START outcomes: after the ARM, the start; a refusal of either
        arms and starts again ARM_RETRY_S later until READY_WAIT_S is spent — an autopilot refuses for a
        while after its pre-arm bit is set (ArduCopter: "Mode change to AUTO failed: requires position"
        until its EKF uses GPS). True: handled here; a final outcome is reported as usual."""
        since = self._start_pending_since
        if o.label not in (ARMING, MISSION_START) or since is None or self.handler is None:
            return False
        if o.executed and o.label == ARMING:
            # once: a re-sent start can find the vehicle disarmed (ArduCopter disarms 10 s after an arming
            # without take-off) and switch it to AUTO on the ground, where it can no longer be armed
            start = [self.handler.command_long(M.MAV_CMD_MISSION_START, 0)]
            for msg in self.confirm.submit(MISSION_START, start, self._timer(), None, None, self._now(), 1):
                self.out.send(msg)
            return True
        if not o.executed and self._timer() - since < READY_WAIT_S:
            self.stats[f"{o.label.replace(' ', '_')}_refused"] += 1
            self._arm_retry_at = self._timer() + ARM_RETRY_S
            return True
        self._start_pending_since = None
        return False

    # ------------------------------------------------------------------ the rejoin point
    def update_resume_course(self) -> None:
        """Where to rejoin the mission — the first waypoint not yet abeam from the active one on (a
        detour may have carried the vehicle past it: flying back would be a U-turn) — and the course to
        it, which the engine judges clear of conflict against. Computed only in the steps that use it
        (``RESUME_JUDGED`` phases, and before a command): a geodesic and the mission's polyline every
        step were ~15 % of a lockstep step's work."""
        self._resume_fresh = True
        mission = self.missions.items
        if not mission or not math.isfinite(self.own.x_m):
            return
        seq = min(max(self.own.mission_seq, 1), len(mission) - 1)
        if seq >= 2 and all(item.lat_deg or item.lon_deg for item in mission[seq - 1 :]):
            if self._mission_xy[0] is not mission:  # once per mission, not per own-state update
                xy = np.array([self.frame.to_local(i.lat_deg, i.lon_deg, 0.0)[:2] for i in mission], float)
                self._mission_xy = (mission, xy)
            seq = first_ahead(self._mission_xy[1], seq, np.array([self.own.x_m, self.own.y_m]))
        self.own.resume_seq = seq
        _, lat, lon, _ = mission[seq]
        self.own.resume_course_rad = geodesic_bearing_point(self.own.lat_deg, self.own.lon_deg, lat, lon)


