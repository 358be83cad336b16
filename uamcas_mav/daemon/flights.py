"""The flights the daemon is in charge of (its phases: ``daemon/flight.py``'s table): the first full own
state judged (already flying after a restart, a departure of its own, or watching for one a pilot
starts), take-off and touch-down by the one airborne judgement (``OwnTracker.on_ground``), the
departure's ground decisions (the route uploaded, or the flight postponed), a mission the GCS replaced.

Reads the own state, says through ``Output``; the engine's phase and the stack's handler come from the
root as getters, and a new flight's engine and authority are the root's to make (``on_new_flight``).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.core.ground import DepartureCheck
from uamcas_mav.core.outputs import DepartOnRoute, Manoeuvre, Postpone
from uamcas_mav.daemon.flight import FlightPhase, FlightPhases, Trigger, judge
from uamcas_mav.daemon.inputs import OwnTracker
from uamcas_mav.daemon.mission_client import MissionClient
from uamcas_mav.daemon.output import Output
from uamcas_mav.daemon.stacks import StackHandler
from uamcas_mav.islands.geography import Geography
from uamcas_mav.mavlink.route_mission import route_mission, stack_mission

M = mavlink
F, T = FlightPhase, Trigger


class Flights:
    def __init__(
        self,
        out: Output,
        own: OwnTracker,
        missions: MissionClient,
        geography: Geography,
        departure: DepartureCheck | None,
        *,
        timer: Callable[[], float],
        now: Callable[[], float],
        phase: Callable[[], str],
        handler: Callable[[], StackHandler | None],
        on_new_flight: Callable[[], None],
    ) -> None:
        self.out, self.own, self.missions, self.geography = out, own, missions, geography
        self.departure = departure
        self._timer, self._now, self._phase, self._handler = timer, now, phase, handler
        self._on_new_flight = on_new_flight
        self.phases = FlightPhases()
        self._mission_total: int | None = None  # MISSION_CURRENT.total as last seen (a change: new mission)
        self._mission_id = 0
        self._said_not_mission = False
        self._mission_started = False

    def fire(self, trigger: Trigger, reason: str) -> None:
        """The flight-phase change a trigger makes (``daemon/flight.py``'s EVENTS), said; none, nothing."""
        ch = self.phases.fire(trigger, reason)
        if ch is None:
            return
        label = f"flight {ch.source.value} -> {ch.target.value}"
        self.out.event(self._now(), self._phase(), label, None, reason)
        change = {"from": ch.source.value, "to": ch.target.value, "reason": reason}
        self.out.publish("flight_phase", self._now(), change)

    def _judge(self) -> Trigger | None:
        """The flight trigger of what the vehicle reports now (``daemon/flight.py``'s ``judge``)."""
        handler = self._handler()
        return judge(self.phases.phase, own_state=handler is not None and math.isfinite(self.own.z_m),
                     on_ground=self.own.on_ground, in_mission=handler is not None and self.own.mode == handler.auto,
                     departure_to_run=self.departure is not None and not self._mission_started)  # fmt: skip

    def acquire(self, now_s: float) -> bool:
        """Judge the first full own state: already flying, a departure of the daemon's own, or watching."""
        trigger = self._judge()
        if trigger is None:
            return False
        assert self._handler() is not None
        if trigger is T.FOUND_FLYING:
            self.departure = None
            self._mission_started = True
            self.fire(trigger, "found flying")
            self.out.event(
                now_s,
                self._phase(),
                "re-acquired in flight",
                None,
                f"mode {self._handler().mode_name(self.own.mode)}, altitude {self.own.z_m:.0f} m above V1",
            )
            self.out.statustext(M.MAV_SEVERITY_NOTICE, "UAM-CAS: started in flight, reading the mission")
            self._download_mission()
        elif trigger is T.DEPARTURE_TO_RUN:
            assert self.departure is not None
            self.fire(trigger, f"departure check at t={self.departure.next_check_s or 0:.0f} s")
        else:
            auto = self._handler().mode_name(self._handler().auto)
            self._watch(trigger, f"no departure of its own: a flight started in {auto} is acquired at take-off "
                                 "(--depart-at S: the daemon starts one)")  # fmt: skip
        return True

    def _watch(self, trigger: Trigger, reason: str) -> None:
        self.fire(trigger, reason)
        self.out.statustext(M.MAV_SEVERITY_INFO, "UAM-CAS: watching for a flight in the mission mode")

    def _download_mission(self) -> None:
        for r in self.missions.download(self._timer()):
            self.out.send(r)

    def edges(self, now_s: float) -> Trigger | None:
        """Take-off and touch-down, by the one airborne judgement (``OwnTracker.on_ground``)."""
        assert self._handler() is not None
        phase, trigger = self.phases.phase, self._judge()
        if trigger is T.TOOK_OFF:
            self.fire(trigger, "took off on the cleared route")
        elif trigger in (T.OUTSIDE_MISSION, T.MISSION_TAKE_OFF):
            if trigger is T.OUTSIDE_MISSION:
                if not self._said_not_mission:
                    self._said_not_mission = True
                    self.out.event(now_s, self._phase(), "not acquired", None,
                                f"airborne in {self._handler().mode_name(self.own.mode)}, not the mission")  # fmt: skip
                return trigger
            # a new flight: the engine and the authority afresh (the root's), then said
            self._on_new_flight()
            self._said_not_mission = False
            self.fire(trigger, "flight acquired")
            mode = self._handler().mode_name(self.own.mode)
            self.out.event(now_s, self._phase(), "flight acquired", None, f"airborne in {mode}")
            self.out.statustext(M.MAV_SEVERITY_NOTICE, "UAM-CAS: flight acquired, reading the mission")
            self._download_mission()
        elif trigger is T.TOUCHED_DOWN:
            self.fire(trigger, "touched down" if self.own.armed else "landed and disarmed")
            self.departure = None
        if phase is not F.WAITING:
            self._mission_changes(now_s)
        return trigger

    def _mission_changes(self, now_s: float) -> None:
        """A mission replaced by the GCS (MISSION_CURRENT's total or mission_id changes): read it again."""
        total, mid = self.own.mission_total, self.own.mission_id
        if total is None and not mid:
            return
        changed = (self._mission_total is not None and total != self._mission_total) or (
            self._mission_id and mid != self._mission_id
        )
        self._mission_total, self._mission_id = total, mid
        if changed and self.missions.state not in ("uploading", "downloading"):
            self.out.event(now_s, self._phase(), "mission changed", None, f"{total} items: reading it again")
            self._download_mission()

    def ground(self, decision: Manoeuvre, now_s: float) -> None:
        extra = (
            {"route": decision.route, "ground_delay_s": decision.ground_delay_s}
            if isinstance(decision, DepartOnRoute)
            else {}
        )
        self.out.event(now_s, "ground", decision.describe(), decision.track_id, decision.reason, **extra)
        self.out.statustext(M.MAV_SEVERITY_NOTICE, f"UAM-CAS: {decision.describe()}")
        self.out.publish(
            "departure",
            now_s,
            {"decision": decision.describe(), "reason": decision.reason, "route": extra.get("route"),
             "ground_delay_s": extra.get("ground_delay_s")},
        )  # fmt: skip
        if isinstance(decision, DepartOnRoute):
            assert self._handler() is not None
            items = stack_mission(route_mission(self.geography, decision.route), self._handler().convention)
            for r in self.missions.upload(items, self._timer()):
                self.out.send(r)
        elif isinstance(decision, Postpone):
            self.out.statustext(M.MAV_SEVERITY_WARNING, "UAM-CAS: flight postponed, activity has not cleared")
            self._watch(T.POSTPONED, "flight postponed")

    def mission_done(self, done: str | None) -> bool:
        if done == "uploaded" and not self._mission_started and self._handler() is not None:
            self._mission_started = True
            self._mission_total = None  # our own upload: the next MISSION_CURRENT is the new baseline
            return True
        elif done == "refused":
            why = ", ".join(k for k in self.missions.stats if k.startswith("upload_ack_"))
            self.out.event(self._now(), "ground", "mission upload refused", None, why, status="failed")
            self.out.statustext(M.MAV_SEVERITY_CRITICAL, "UAM-CAS: mission upload refused by the autopilot")
            self.out.publish("alert", self._now(), {"level": "CRITICAL", "reason": f"mission upload refused ({why})",
                                                 "track": None})  # fmt: skip
        elif done == "downloaded":
            items = f"{len(self.missions.items)} items"
            self.out.event(self._now(), self._phase(), "mission read", None, items)
        return False

