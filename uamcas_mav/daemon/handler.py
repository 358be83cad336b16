"""Manoeuvre requests to flight-stack commands, for stacks that number their modes as ArduPilot
does (ArduCopter, ArduPlane QuadPlane, and the built-in SITL, which emulates them).

The engine asks; this turns the request into a mode change plus a guided target, and the daemon
reports what the autopilot *accepted* (COMMAND_ACK), never just what was asked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.core.outputs import (
    Continue,
    DescendAndHover,
    DivertTo,
    Hover,
    Manoeuvre,
    ParallelOffset,
    ResumeRoute,
    TurnTo,
)
from uamcas_mav.daemon.inputs import OwnTracker
from uamcas_mav.geo.frame import Frame, geodesic_point

M = mavlink
COPTER_GUIDED, COPTER_AUTO, COPTER_LAND = 4, 3, 9
PLANE_GUIDED, PLANE_AUTO, PLANE_LAND = 15, 10, 20
TURN_LEG_M = 20_000.0  # a heading is flown as a guided target this far along it


@dataclass(frozen=True)
class Command:
    """One command to send, and the manoeuvre it executes."""

    msg: Any
    command: int  # MAV_CMD, for matching the COMMAND_ACK


class ArduPilotHandler:
    def __init__(self, mav: Any, frame: Frame, winged: bool, target: tuple[int, int] = (1, 1)) -> None:
        self.mav = mav
        self.frame = frame
        self.guided, self.auto, self.land = (
            (PLANE_GUIDED, PLANE_AUTO, PLANE_LAND) if winged else (COPTER_GUIDED, COPTER_AUTO, COPTER_LAND)
        )
        self.target = target

    def command_long(self, cmd: int, *p: float) -> Command:
        params = [*p, 0, 0, 0, 0, 0, 0, 0][:7]
        return Command(self.mav.command_long_encode(*self.target, cmd, 0, *params), cmd)

    def _mode(self, number: int) -> Command:
        return self.command_long(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)

    def _reposition(self, lat: float, lon: float, alt_amsl_m: float) -> Command:
        msg = self.mav.command_int_encode(
            *self.target,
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

    def commands(self, m: Manoeuvre, own: OwnTracker) -> list[Command]:
        lat, lon, alt = (float(v) for v in self.frame.to_geodetic(own.x_m, own.y_m, own.z_m))
        if isinstance(m, Continue):
            return []
        if isinstance(m, Hover):
            return [self._mode(self.guided), self._reposition(lat, lon, alt)]
        if isinstance(m, DescendAndHover):
            return [self._mode(self.guided), self._reposition(lat, lon, m.alt_amsl_m)]
        if isinstance(m, TurnTo):
            la, lo = geodesic_point(lat, lon, m.course_rad, TURN_LEG_M)
            return [self._mode(self.guided), self._reposition(la, lo, alt)]
        if isinstance(m, ParallelOffset):
            course = own.resume_course_rad if own.resume_course_rad is not None else own.heading_rad
            side = 1.0 if m.side == "right" else -1.0
            la, lo = geodesic_point(lat, lon, course + side * math.radians(90), m.offset_m)
            la, lo = geodesic_point(la, lo, course, TURN_LEG_M)
            return [self._mode(self.guided), self._reposition(la, lo, alt)]
        if isinstance(m, DivertTo):
            return [self._mode(self.guided), self._reposition(m.lat_deg, m.lon_deg, alt)]
        if isinstance(m, ResumeRoute):
            return [self.command_long(M.MAV_CMD_DO_SET_MISSION_CURRENT, own.mission_seq), self._mode(self.auto)]
        raise TypeError(f"not an airborne manoeuvre: {m!r}")

    def land_here(self) -> Command:
        return self._mode(self.land)
