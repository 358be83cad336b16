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


P = FlightPhase
#: Legal transitions: source -> targets. A reboot (back to WAITING) is legal from everywhere.
TRANSITIONS: dict[FlightPhase, frozenset[FlightPhase]] = {
    P.WAITING: frozenset({P.DEPARTURE, P.WATCHING, P.AIRBORNE}),
    P.DEPARTURE: frozenset({P.AIRBORNE, P.WATCHING, P.WAITING}),
    P.WATCHING: frozenset({P.AIRBORNE, P.WAITING}),
    P.AIRBORNE: frozenset({P.LANDED, P.WAITING}),
    P.LANDED: frozenset({P.AIRBORNE, P.WAITING}),
}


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
