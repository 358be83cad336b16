"""What every flight-stack handler offers the daemon, and the commands it builds.

A handler turns the engine's manoeuvre requests into one stack's commands and reads that
stack's mode numbers. The daemon never hard-codes a mode number: it asks the handler whether a
mode is the mission, its guided mode, a landing, or the autopilot's own avoidance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.core.outputs import Manoeuvre
from uamcas_mav.daemon.inputs import OwnTracker
from uamcas_mav.daemon.limits import LimitParam
from uamcas_mav.geo.frame import geodesic_point
from uamcas_mav.mavlink.route_mission import Convention

M = mavlink
TURN_LEG_M = 20_000.0  # a heading is flown as a guided target this far along it


@dataclass
class Command:
    """One command to send, with what confirms it."""

    msg: Any
    command: int  # MAV_CMD, matched against COMMAND_ACK.command
    mode: int | None = None  # the custom mode the vehicle is in once this is executed, if any


class StackHandler(Protocol):
    name: str
    guided: int  # the custom mode the daemon flies its manoeuvres in
    auto: int  # the mission mode
    convention: Convention  # how a route is written as this stack's mission
    limits: tuple[LimitParam, ...]  # the parameters that hold its speed limits
    unwanted_streams: tuple[int, ...]  # high-rate streams it sends unasked that the daemon turns off

    def commands(self, m: Manoeuvre, own: OwnTracker) -> list[Command]: ...
    def land_here(self) -> list[Command]: ...
    def command_long(self, cmd: int, *p: float) -> Command: ...
    def periodic(self, own: OwnTracker) -> list[Any]: ...
    def mode_name(self, mode: int) -> str: ...
    def is_landing(self, mode: int) -> bool: ...
    def is_own_avoidance(self, mode: int) -> bool: ...


def command_long(mav: Any, target: tuple[int, int], cmd: int, *p: float, mode: int | None = None) -> Command:
    params = [*p, 0, 0, 0, 0, 0, 0, 0][:7]
    return Command(mav.command_long_encode(*target, cmd, 0, *params), cmd, mode)


def reposition(mav: Any, target: tuple[int, int], lat: float, lon: float, alt_amsl_m: float) -> Command:
    msg = mav.command_int_encode(
        *target,
        M.MAV_FRAME_GLOBAL_INT,
        M.MAV_CMD_DO_REPOSITION,
        0,
        0,
        -1,
        M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE,
        0,
        math.nan,
        round(lat * 1e7),
        round(lon * 1e7),
        alt_amsl_m,
    )
    return Command(msg, M.MAV_CMD_DO_REPOSITION)


def stopping_point(lat: float, lon: float, own: OwnTracker, decel_m_s2: float) -> tuple[float, float]:
    """Where the vehicle comes to rest braking at its configured deceleration: the hover target.
    (A target at the current position would make it overshoot while braking and fly back.)"""
    speed = math.hypot(own.ve, own.vn)
    if not math.isfinite(speed) or speed < 0.5:
        return lat, lon
    return geodesic_point(lat, lon, math.atan2(own.ve, own.vn), speed * speed / (2.0 * decel_m_s2))


#: a parallel path is joined at 30 deg, then proportionally within this distance of it (as the
#: in-process ownship flies an offset): the guided target is kept this far ahead of the vehicle
PATH_JOIN_RAD = math.radians(30.0)
PATH_NEAR_M = 500.0


@dataclass
class ParallelPath:
    """A parallel offset flown by a guided target that moves ahead along the path (a carrot): a
    single far target would join the path at a few degrees and overtake the intruder beside it.
    The path is ``offset_m`` to the side of the straight line through ``base_xy`` along the course
    (where the vehicle was when the first offset began): an increased offset keeps that line."""

    base_xy: tuple[float, float]
    course_rad: float
    lateral_m: float  # + right of the course

    def target_xy(self, x_m: float, y_m: float) -> tuple[float, float]:
        ux, uy = math.sin(self.course_rad), math.cos(self.course_rad)
        rx, ry = uy, -ux  # to the right of the course
        dx, dy = x_m - self.base_xy[0], y_m - self.base_xy[1]
        along, across = dx * ux + dy * uy, dx * rx + dy * ry
        lead = max(abs(self.lateral_m - across), PATH_NEAR_M) / math.tan(PATH_JOIN_RAD)
        return (
            self.base_xy[0] + ux * (along + lead) + rx * self.lateral_m,
            self.base_xy[1] + uy * (along + lead) + ry * self.lateral_m,
        )
