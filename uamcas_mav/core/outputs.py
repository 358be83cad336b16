"""What the engine returns: typed manoeuvre requests, alerts and phase changes.

A manoeuvre here is a *request*: the flight-stack handler turns it into commands and reports
what was actually executed. Altitudes carry their datum in the name (``alt_m`` is above the
take-off vertiport, the frame's z; ``alt_amsl_m`` above mean sea level).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Literal

Side = Literal["right", "left"]


@dataclass(frozen=True)
class Manoeuvre:
    """Base of all requests; ``track_id`` is the track that caused it (None for route events)."""

    t_s: float
    track_id: int | None
    reason: str

    @property
    def kind(self) -> str:
        return type(self).__name__

    def describe(self) -> str:
        return self.kind


@dataclass(frozen=True)
class Continue(Manoeuvre):
    """Keep flying the route: the ownship has right of way (SERA.3210)."""


@dataclass(frozen=True)
class Hover(Manoeuvre):
    """Decelerate to forward speed 0 and hold position."""


@dataclass(frozen=True)
class DescendAndHover(Manoeuvre):
    alt_m: float
    alt_amsl_m: float

    def describe(self) -> str:
        return f"DescendAndHover to {self.alt_m:.1f} m above V1 ({self.alt_amsl_m:.1f} m AMSL)"


@dataclass(frozen=True)
class TurnTo(Manoeuvre):
    course_rad: float
    side: Side

    def describe(self) -> str:
        return f"TurnTo {math.degrees(self.course_rad):.0f} deg ({self.side})"


@dataclass(frozen=True)
class ParallelOffset(Manoeuvre):
    offset_m: float
    side: Side

    def describe(self) -> str:
        return f"ParallelOffset {self.offset_m:.0f} m {self.side}"


@dataclass(frozen=True)
class DivertTo(Manoeuvre):
    vertiport: str
    lat_deg: float
    lon_deg: float

    def describe(self) -> str:
        return f"DivertTo {self.vertiport}"


@dataclass(frozen=True)
class ResumeRoute(Manoeuvre):
    """Clear of conflict: rejoin the mission."""


@dataclass(frozen=True)
class HoldOnGround(Manoeuvre):
    until_s: float

    def describe(self) -> str:
        return f"HoldOnGround until {self.until_s:.0f} s"


@dataclass(frozen=True)
class DepartOnRoute(Manoeuvre):
    route: str
    ground_delay_s: float

    def describe(self) -> str:
        return f"DepartOnRoute {self.route} (ground delay {self.ground_delay_s:.0f} s)"


@dataclass(frozen=True)
class Postpone(Manoeuvre):
    """Intruder activity has not cleared: the flight is postponed (ground delay infinite)."""


class AlertLevel(enum.IntEnum):
    INFO = 0
    CAUTION = 1
    WARNING = 2
    COLLISION = 3
    DEGRADED = 4


@dataclass(frozen=True)
class Alert:
    t_s: float
    level: AlertLevel
    reason: str
    track_id: int | None = None
