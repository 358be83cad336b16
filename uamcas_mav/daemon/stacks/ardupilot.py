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
from uamcas_mav.daemon.stacks.base import (
    TURN_LEG_M,
    Command,
    ParallelPath,
    command_long,
    reposition,
    stopping_point,
)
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
        self._path: ParallelPath | None = None  # a parallel offset being flown, its target moved ahead
        self._path_sent = (math.nan, math.nan, math.nan)  # x, y of the target last sent, and its altitude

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
        lat, lon, alt = self.frame.point_to_geodetic(own.x_m, own.y_m, own.z_m)
        if isinstance(m, Continue):
            return []
        previous, self._path = self._path, None
        if isinstance(m, ParallelOffset):
            self._path = path_for(own, m, previous)
            x, y = self._path.target_xy(own.x_m, own.y_m)
            self._path_sent = (x, y, alt)
            tlat, tlon, _ = self.frame.point_to_geodetic(x, y, 0.0)
            return self._goto(float(tlat), float(tlon), alt)
        if isinstance(m, Hover):
            return self._goto(*stopping_point(lat, lon, own, self.decel_m_s2), alt)
        if isinstance(m, DescendAndHover):
            return self._goto(*stopping_point(lat, lon, own, self.decel_m_s2), m.alt_amsl_m)
        if isinstance(m, TurnTo):
            return self._goto(*geodesic_point(lat, lon, m.course_rad, TURN_LEG_M), alt)
        if isinstance(m, DivertTo):
            return self._goto(m.lat_deg, m.lon_deg, alt)
        if isinstance(m, ResumeRoute):
            # the first item not yet abeam, once it is known and past the take-off: a resume must never send
            # the vehicle back to item 1 (the take-off at V1), nor back to a waypoint a detour carried it past;
            # AUTO alone resumes ArduPilot's current item
            seq = own.resume_seq if own.resume_seq >= 2 else own.mission_seq
            if seq < 2:
                return [self._mode(self.auto)]
            return [self.command_long(M.MAV_CMD_DO_SET_MISSION_CURRENT, seq), self._mode(self.auto)]
        raise TypeError(f"not an airborne manoeuvre: {m!r}")

    def land_here(self) -> list[Command]:
        self._path = None
        return [self._mode(self.land)]

    def periodic(self, own: OwnTracker) -> list[Any]:
        """ArduPilot holds a guided target without a setpoint stream; a parallel path's target is moved
        ahead (once it is a quarter of its distance off) so that the vehicle keeps flying the path."""
        if self._path is None or not math.isfinite(own.x_m):
            return []
        x, y = self._path.target_xy(own.x_m, own.y_m)
        sent_m = math.hypot(self._path_sent[0] - own.x_m, self._path_sent[1] - own.y_m)
        if math.hypot(x - self._path_sent[0], y - self._path_sent[1]) < 0.25 * sent_m:
            return []  # the target sent is still far enough ahead and close to where it should be
        self._path_sent = (x, y, self._path_sent[2])
        lat, lon, _ = self.frame.point_to_geodetic(x, y, 0.0)
        return [reposition(self.mav, self.target, float(lat), float(lon), self._path_sent[2]).msg]


def path_for(own: OwnTracker, m: ParallelOffset, previous: ParallelPath | None) -> ParallelPath:
    """The parallel path ``offset_m`` to the side of the route's course through where the vehicle is
    (or, for an increased offset, through where the first offset began)."""
    lateral = m.offset_m if m.side == "right" else -m.offset_m
    if previous is not None:
        return ParallelPath(previous.base_xy, previous.course_rad, lateral)
    course = own.resume_course_rad if own.resume_course_rad is not None else own.heading_rad
    return ParallelPath((own.x_m, own.y_m), course, lateral)
