"""The daemon's flight phases, as a table beside the core's CAS phases (STYLE: state machines are
tables): which flight the daemon is in charge of, independent of what the CAS decides in it.

- ``waiting``: no autopilot or no own state yet (and after a reboot);
- ``departure``: the daemon runs its own take-off delay check, then uploads and starts the route;
- ``watching``: on the ground with no departure of its own — a pilot or GCS may start a flight;
- ``airborne``: the daemon has a flight: it avoids (what it may command is the authority's call);
- ``landed``: the flight touched down; the next take-off in the mission mode is a new flight.

The judgement "airborne or not" is ``OwnTracker.on_ground`` alone (daemon/inputs.py): the same
judgement starts a flight here, re-acquires one after a restart, and is the engine's landed flag.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from uamcas_mav.errors import UamcasError


class FlightPhase(Enum):
    WAITING = "waiting"
    DEPARTURE = "departure"
    WATCHING = "watching"
    AIRBORNE = "airborne"
    LANDED = "landed"


class Trigger(Enum):
    """What the vehicle's reports (and the daemon's own ground check) say happened, judged by ``judge``."""

    FOUND_FLYING = "found flying"  # the first full own state is airborne: re-acquired (a restart)
    DEPARTURE_TO_RUN = "departure to run"  # ... on the ground, and the daemon has a departure of its own
    NO_DEPARTURE = "no departure"  # ... on the ground, and none: a pilot or a GCS may start a flight
    TOOK_OFF = "took off"  # airborne after the daemon's own departure
    MISSION_TAKE_OFF = "took off in the mission mode"  # airborne in the mission mode, watching or landed
    OUTSIDE_MISSION = "airborne outside the mission"  # airborne in another mode: no flight of the daemon's
    POSTPONED = "postponed"  # the daemon's ground check postponed its departure
    TOUCHED_DOWN = "touched down"
    REBOOTED = "rebooted"  # the autopilot's clock went back


P, T = FlightPhase, Trigger
#: (phase, trigger) -> the next phase, in the manner of h11's EVENT_TRIGGERED_TRANSITIONS. A trigger a
#: phase does not list changes nothing there (``OUTSIDE_MISSION`` is said, not flown); a reboot goes back
#: to WAITING from everywhere else.
EVENTS: dict[tuple[FlightPhase, Trigger], FlightPhase] = {
    (P.WAITING, T.FOUND_FLYING): P.AIRBORNE,
    (P.WAITING, T.DEPARTURE_TO_RUN): P.DEPARTURE,
    (P.WAITING, T.NO_DEPARTURE): P.WATCHING,
    (P.DEPARTURE, T.TOOK_OFF): P.AIRBORNE,
    (P.DEPARTURE, T.POSTPONED): P.WATCHING,
    (P.WATCHING, T.MISSION_TAKE_OFF): P.AIRBORNE,
    (P.LANDED, T.MISSION_TAKE_OFF): P.AIRBORNE,
    (P.AIRBORNE, T.TOUCHED_DOWN): P.LANDED,
    **{(phase, T.REBOOTED): P.WAITING for phase in P if phase is not P.WAITING},
}
#: Legal transitions: source -> targets (what EVENTS allows; docs and tests draw it)
TRANSITIONS: dict[FlightPhase, frozenset[FlightPhase]] = {
    phase: frozenset(target for (source, _), target in EVENTS.items() if source is phase) for phase in P
}


def judge(
    phase: FlightPhase, *, own_state: bool, on_ground: bool, in_mission: bool, departure_to_run: bool
) -> Trigger | None:
    """The trigger that what the vehicle reports makes in this phase, or None. Pure: the one airborne
    judgement (``OwnTracker.on_ground``), whether it flies the mission mode, and whether the daemon has a
    departure of its own still to run. ``own_state``: a full own state has been read (WAITING acts on
    nothing less). POSTPONED and REBOOTED come from the ground check and the clock, not from here."""
    if phase is P.WAITING:
        if not own_state:
            return None
        if not on_ground:
            return T.FOUND_FLYING
        return T.DEPARTURE_TO_RUN if departure_to_run else T.NO_DEPARTURE
    if phase is P.DEPARTURE:
        return None if on_ground else T.TOOK_OFF
    if phase in (P.WATCHING, P.LANDED):
        if on_ground:
            return None
        return T.MISSION_TAKE_OFF if in_mission else T.OUTSIDE_MISSION
    return T.TOUCHED_DOWN if on_ground else None  # AIRBORNE


class IllegalFlightTransition(UamcasError):
    """A bug in the daemon: a flight-phase change the table does not allow."""


@dataclass(frozen=True)
class FlightChange:
    source: FlightPhase
    target: FlightPhase
    reason: str


class FlightPhases:
    def __init__(self) -> None:
        self.phase = P.WAITING
        self.flights = 0  # flights the daemon has been in charge of

    def fire(self, trigger: Trigger, reason: str) -> FlightChange | None:
        """The change ``trigger`` makes in this phase (EVENTS), or None where it makes none."""
        target = EVENTS.get((self.phase, trigger))
        return None if target is None else self.to(target, reason)

    def to(self, target: FlightPhase, reason: str) -> FlightChange:
        if target not in TRANSITIONS[self.phase]:
            raise IllegalFlightTransition(f"{self.phase.value} -> {target.value} ({reason})")
        change = FlightChange(self.phase, target, reason)
        self.phase = target
        if target is P.AIRBORNE:
            self.flights += 1
        return change

    @property
    def in_charge(self) -> bool:
        """The daemon has a flight and may avoid (the authority decides whether it may command)."""
        return self.phase is P.AIRBORNE
