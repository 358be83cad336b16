"""PX4: external setpoints only in OFFBOARD (main mode 6), streamed at >= 2 Hz or PX4 leaves it.

PX4's custom_mode packs main mode into bits 16-23 and sub mode into bits 24-31 (pymavlink's
``px4_map`` and constants); DO_SET_MODE takes them as param2 / param3. The mission is AUTO
(main 4) / MISSION (sub 4), landing AUTO / LAND (sub 6). PX4's own traffic avoidance does nothing
in OFFBOARD, so while the daemon flies an avoidance it is the only one avoiding. The resume is
AUTO.MISSION alone (PX4 continues its current item). Each manoeuvre
becomes a position setpoint that ``periodic`` keeps streaming; the first one goes out *before*
the mode switch, as PX4 requires.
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
from uamcas_mav.daemon.stacks.ardupilot import path_for
from uamcas_mav.daemon.stacks.base import TURN_LEG_M, Command, ParallelPath, command_long, stopping_point
from uamcas_mav.geo.frame import Frame, geodesic_point

M = mavlink
POSITION_ONLY = 0b0000_1101_1111_1000  # ignore velocity, acceleration, yaw rate: position + yaw


def px4_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


OFFBOARD = px4_mode(mavutil.PX4_CUSTOM_MAIN_MODE_OFFBOARD)
MISSION = px4_mode(mavutil.PX4_CUSTOM_MAIN_MODE_AUTO, mavutil.PX4_CUSTOM_SUB_MODE_AUTO_MISSION)
LAND = px4_mode(mavutil.PX4_CUSTOM_MAIN_MODE_AUTO, mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LAND)


class Px4Handler:
    name = "PX4"
    guided = OFFBOARD
    auto = MISSION
    convention = "px4"
    #: what PX4's onboard link streams unasked at high rates and the daemon does not use (turned off)
    unwanted_streams = (
        M.MAVLINK_MSG_ID_HIGHRES_IMU, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        M.MAVLINK_MSG_ID_ODOMETRY, M.MAVLINK_MSG_ID_ALTITUDE, M.MAVLINK_MSG_ID_DISTANCE_SENSOR,
        M.MAVLINK_MSG_ID_ATTITUDE_TARGET, M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
    )  # fmt: skip
    limits = (
        LimitParam("cruise_m_s", ("MPC_XY_CRUISE",), 1.0),
        LimitParam("climb_m_s", ("MPC_Z_VEL_MAX_UP",), 1.0),
        LimitParam("descent_m_s", ("MPC_Z_VEL_MAX_DN",), 1.0),
    )

    def __init__(self, mav: Any, frame: Frame, decel_m_s2: float = 2.0, target: tuple[int, int] = (1, 1)) -> None:
        self.mav = mav
        self.decel_m_s2 = decel_m_s2
        self.frame = frame
        self.target = target
        self._setpoint: tuple[float, float, float, float] | None = None  # lat, lon, alt AMSL, yaw
        self._path: ParallelPath | None = None  # a parallel offset: the setpoint moves ahead along it

    def mode_name(self, mode: int) -> str:
        main, sub = (mode >> 16) & 0xFF, (mode >> 24) & 0xFF
        for name, (_, m, s) in mavutil.px4_map.items():
            if (m, s) == (main, sub):
                return name
        return f"PX4({main},{sub})"

    def is_landing(self, mode: int) -> bool:
        return mode == LAND

    def is_own_avoidance(self, mode: int) -> bool:
        return False  # PX4 has no avoidance mode of its own that takes the vehicle from the daemon

    def command_long(self, cmd: int, *p: float) -> Command:
        return command_long(self.mav, self.target, cmd, *p)

    def _mode(self, mode: int) -> Command:
        main, sub = (mode >> 16) & 0xFF, (mode >> 24) & 0xFF
        return command_long(
            self.mav, self.target, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub, mode=mode
        )

    def _target_msg(self) -> Any:
        assert self._setpoint is not None
        lat, lon, alt, yaw = self._setpoint
        return self.mav.set_position_target_global_int_encode(
            0, *self.target, M.MAV_FRAME_GLOBAL_INT, POSITION_ONLY,
            round(lat * 1e7), round(lon * 1e7), alt, 0, 0, 0, 0, 0, 0, yaw, 0,
        )  # fmt: skip

    def _goto(self, lat: float, lon: float, alt: float, yaw: float) -> list[Command]:
        self._setpoint = (lat, lon, alt, yaw)
        first = Command(self._target_msg(), -1)  # a setpoint has no ACK: confirmed by the mode switch
        return [first, self._mode(OFFBOARD)]

    def commands(self, m: Manoeuvre, own: OwnTracker) -> list[Command]:
        lat, lon, alt = self.frame.point_to_geodetic(own.x_m, own.y_m, own.z_m)
        yaw = own.heading_rad
        if isinstance(m, Continue):
            return []
        previous, self._path = self._path, None
        if isinstance(m, Hover):
            return self._goto(*stopping_point(lat, lon, own, self.decel_m_s2), alt, yaw)
        if isinstance(m, DescendAndHover):
            return self._goto(*stopping_point(lat, lon, own, self.decel_m_s2), m.alt_amsl_m, yaw)
        if isinstance(m, TurnTo):
            return self._goto(*geodesic_point(lat, lon, m.course_rad, TURN_LEG_M), alt, m.course_rad)
        if isinstance(m, ParallelOffset):
            self._path = path_for(own, m, previous)
            tlat, tlon, _ = self.frame.point_to_geodetic(*self._path.target_xy(own.x_m, own.y_m), 0.0)
            return self._goto(float(tlat), float(tlon), alt, self._path.course_rad)
        if isinstance(m, DivertTo):
            return self._goto(m.lat_deg, m.lon_deg, alt, yaw)
        if isinstance(m, ResumeRoute):
            # AUTO.MISSION resumes at PX4's current item by itself; PX4 answers DO_SET_MISSION_CURRENT
            # UNSUPPORTED, which would escalate a resume that did happen.
            self._setpoint = None
            return [self._mode(MISSION)]
        raise TypeError(f"not an airborne manoeuvre: {m!r}")

    def land_here(self) -> list[Command]:
        self._setpoint = self._path = None
        return [self._mode(LAND)]

    def periodic(self, own: OwnTracker) -> list[Any]:
        """The setpoint stream OFFBOARD needs (call at >= 2 Hz while a manoeuvre is flown); on a
        parallel path the setpoint moves ahead with the vehicle."""
        if self._setpoint is None:
            return []
        if self._path is not None and math.isfinite(own.x_m):
            lat, lon, _ = self.frame.point_to_geodetic(*self._path.target_xy(own.x_m, own.y_m), 0.0)
            self._setpoint = (float(lat), float(lon), *self._setpoint[2:])
        return [self._target_msg()]
