"""Direction classes of a track relative to the ownship, and right of way per SERA.3210.

SERA.3210(c): head-on, both alter heading to the right; converging, the aircraft that has the
other on its right gives way; overtaking, the overtaken aircraft has right of way and the
overtaking one keeps out of the way by altering heading to the right.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from uamcas_mav.islands.manoeuvres import DirectionParams

_TWO_PI = 2 * math.pi


class Direction(enum.Enum):
    RIGHT = "right"
    LEFT = "left"
    HEAD_ON = "head-on"
    SAME = "same direction"


@dataclass(frozen=True)
class Geometry:
    direction: Direction
    ahead: bool  # the track is in front of the ownship's beam
    relative_bearing_rad: float  # + to the right of the ownship's course


def _wrap_pi(angle_rad: float) -> float:
    """``geo.frame.wrap_pi`` of one angle in plain floats (the same arithmetic): an encounter's first
    step classifies it, on the path from the report to the command."""
    return math.pi - (math.pi - angle_rad) % _TWO_PI


def classify(
    own_course_rad: float,
    rel_x_m: float,
    rel_y_m: float,
    track_ve_m_s: float,
    track_vn_m_s: float,
    params: DirectionParams,
) -> Geometry:
    bearing = _wrap_pi(math.atan2(rel_x_m, rel_y_m) % _TWO_PI - own_course_rad)
    ahead = abs(bearing) < math.pi / 2
    speed = math.hypot(track_ve_m_s, track_vn_m_s)
    if speed < params.stationary_speed_m_s:
        # A hovering drone has no course: ahead of us it closes like a head-on one.
        direction = Direction.HEAD_ON if ahead else (Direction.RIGHT if bearing > 0 else Direction.LEFT)
        return Geometry(direction, ahead, bearing)
    dpsi = _wrap_pi(math.atan2(track_ve_m_s, track_vn_m_s) % _TWO_PI - own_course_rad)
    if abs(dpsi) >= params.head_on_min_rad:
        direction = Direction.HEAD_ON
    elif abs(dpsi) <= params.same_direction_max_rad:
        direction = Direction.SAME
    else:
        # Converging: a track crossing our path from right to left flies a course to the left of ours
        # (dpsi < 0). Its course says which side it comes from even when it is nearly dead ahead,
        # where the sign of the bearing is noise (an encounter just past a waypoint turn, say).
        direction = Direction.RIGHT if dpsi < 0 else Direction.LEFT
    return Geometry(direction, ahead, bearing)


def intruder_has_right_of_way(geometry: Geometry) -> bool:
    """SERA.3210 for the ownship's side of the encounter (head-on: neither, both turn right)."""
    if geometry.direction is Direction.RIGHT:
        return True
    if geometry.direction is Direction.SAME:
        return geometry.ahead  # we are overtaking it
    return False
