"""ArduPilot: ArduCopter, and ArduPlane with QuadPlane (also what the built-in SITL emulates).

Modes (ArduCopter/mode.h, ArduPlane/mode.h; names from pymavlink's table): Copter GUIDED 4,
AUTO 3, LOITER 5, RTL 6, LAND 9, AVOID_ADSB 19; Plane GUIDED 15, AUTO 10, QLOITER 19, QLAND 20,
AVOID_ADSB 14. Guided commands are ignored while ArduPilot flies its own AVOID_ADSB, so the daemon
treats that mode as the autopilot having taken over. A QuadPlane hovers in GUIDED only with
Q_GUIDED_MODE = 1 (else it loiters around the target on its wing).
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink import mavutil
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
from uamcas_mav.daemon.limits import LimitParam
from uamcas_mav.daemon.stacks.base import TURN_LEG_M, Command, command_long, reposition, stopping_point
from uamcas_mav.geo.frame import Frame, geodesic_point

M = mavlink
WINGED_TYPES = frozenset({1, 19, 20, 21, 22, 23, 24})  # FIXED_WING and the VTOL types: ArduPlane
#: (guided, auto, land, own avoidance)
COPTER = (4, 3, 9, 19)
PLANE = (15, 10, 20, 14)
COPTER_LIMITS = (
    LimitParam("cruise_m_s", ("WPNAV_SPEED",), 0.01),
    LimitParam("climb_m_s", ("WPNAV_SPEED_UP",), 0.01),
    LimitParam("descent_m_s", ("WPNAV_SPEED_DN",), 0.01),
)
PLANE_LIMITS = (
    LimitParam("cruise_m_s", ("AIRSPEED_CRUISE",), 1.0),
    LimitParam("cruise_m_s", ("TRIM_ARSPD_CM",), 0.01),  # before ArduPlane 4.5
    LimitParam("climb_m_s", ("Q_WP_SPEED_UP",), 0.01),
    LimitParam("descent_m_s", ("Q_WP_SPEED_DN",), 0.01),
)


class ArduPilotHandler:
    def __init__(
        self, mav: Any, frame: Frame, mav_type: int, decel_m_s2: float = 2.0, target: tuple[int, int] = (1, 1)
    ) -> None:
        self.mav = mav
        self.decel_m_s2 = decel_m_s2
        self.frame = frame
        self.plane = mav_type in WINGED_TYPES
        self.name = "ArduPlane/QuadPlane" if self.plane else "ArduCopter"
        self.guided, self.auto, self.land, self.avoid_adsb = PLANE if self.plane else COPTER
        self.convention = "ardupilot_vtol" if self.plane else "ardupilot"
        self.unwanted_streams: tuple[int, ...] = ()  # a stock ArduPilot port sends nothing unasked
        self.limits = PLANE_LIMITS if self.plane else COPTER_LIMITS
        self._names = mavutil.mode_mapping_bynumber(1 if self.plane else 2)
        self.target = target

    def mode_name(self, mode: int) -> str:
        return self._names.get(mode, f"MODE({mode})")

    def is_landing(self, mode: int) -> bool:
        return mode == self.land

    def is_own_avoidance(self, mode: int) -> bool:
        return mode == self.avoid_adsb

    def command_long(self, cmd: int, *p: float) -> Command:
        return command_long(self.mav, self.target, cmd, *p)

    def _mode(self, number: int) -> Command:
        return command_long(
            self.mav, self.target, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number, mode=number
        )

    def _goto(self, lat: float, lon: float, alt: float) -> list[Command]:
        return [self._mode(self.guided), reposition(self.mav, self.target, lat, lon, alt)]

    def commands(self, m: Manoeuvre, own: OwnTracker) -> list[Command]:
        lat, lon, alt = (float(v) for v in self.frame.to_geodetic(own.x_m, own.y_m, own.z_m))
        if isinstance(m, Continue):
            return []
        if isinstance(m, Hover):
            return self._goto(*stopping_point(lat, lon, own, self.decel_m_s2), alt)
        if isinstance(m, DescendAndHover):
            return self._goto(*stopping_point(lat, lon, own, self.decel_m_s2), m.alt_amsl_m)
        if isinstance(m, TurnTo):
            return self._goto(*geodesic_point(lat, lon, m.course_rad, TURN_LEG_M), alt)
        if isinstance(m, ParallelOffset):
            return self._goto(*offset_target(lat, lon, own, m), alt)
        if isinstance(m, DivertTo):
            return self._goto(m.lat_deg, m.lon_deg, alt)
        if isinstance(m, ResumeRoute):
            # the item that was active, once it is known and past the take-off: a resume must never send the
            # vehicle back to item 1 (the take-off at V1); AUTO alone resumes ArduPilot's current item
            if own.mission_seq < 2:
                return [self._mode(self.auto)]
            return [self.command_long(M.MAV_CMD_DO_SET_MISSION_CURRENT, own.mission_seq), self._mode(self.auto)]
        raise TypeError(f"not an airborne manoeuvre: {m!r}")

    def land_here(self) -> list[Command]:
        return [self._mode(self.land)]

    def periodic(self, own: OwnTracker) -> list[Any]:
        return []  # ArduPilot holds a guided target without a setpoint stream


def offset_target(lat: float, lon: float, own: OwnTracker, m: ParallelOffset) -> tuple[float, float]:
    """A point on the parallel path, far along the route's course."""
    course = own.resume_course_rad if own.resume_course_rad is not None else own.heading_rad
    side = 1.0 if m.side == "right" else -1.0
    la, lo = geodesic_point(lat, lon, course + side * math.radians(90), m.offset_m)
    return geodesic_point(la, lo, course, TURN_LEG_M)
