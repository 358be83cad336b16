"""Wire to core: own state and tracks from MAVLink, in SI and the mission frame.

Altitude-datum policy (the most common bug in this field is mixing them): the core's z is
altitude above the take-off vertiport's elevation. Own state comes from GLOBAL_POSITION_INT
``alt`` (mm AMSL) — never ``relative_alt``, which is above *home* and changes meaning when home
moves; tracks come from ADSB_VEHICLE ``altitude`` when ``altitude_type`` is GEOMETRIC (WGS84,
treated as AMSL to within the local geoid undulation, constant over the mission area), and a
barometric (pressure) altitude is accepted only as AMSL on the standard atmosphere (counted).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.core.inputs import OwnState, TrackBatch
from uamcas_mav.geo.frame import Frame

CLASS_OF_PREFIX = {"DRN": 1, "BRD": 2, "UNK": 0}


def class_code(msg: Any) -> int:
    """The intruder class carried by the detection sensor (docs/sitl.md): callsign prefix, else emitter type."""
    prefix = str(msg.callsign)[:3]
    if prefix in CLASS_OF_PREFIX:
        return CLASS_OF_PREFIX[prefix]
    return 1 if msg.emitter_type == mavlink.ADSB_EMITTER_TYPE_UAV else 0


@dataclass
class OwnTracker:
    """The latest own state as the autopilot reports it."""

    frame: Frame
    t_s: float = math.nan
    x_m: float = math.nan
    y_m: float = math.nan
    z_m: float = math.nan
    ve: float = math.nan
    vn: float = math.nan
    vu: float = math.nan
    heading_rad: float = math.nan
    mode: int = -1
    armed: bool = False
    landed: bool = True
    mission_seq: int = 0
    resume_course_rad: float | None = None

    yaw_rad: float = math.nan  # ATTITUDE: the heading's fallback
    rejected: int = 0  # own-state messages with coordinates off the globe (counted, not used)

    def update(self, msg: Any) -> None:
        t = msg.get_type()
        if t == "GLOBAL_POSITION_INT":
            if abs(msg.lat) > 900_000_000 or abs(msg.lon) > 1_800_000_000:
                self.rejected += 1
                return
            x, y, z = self.frame.to_local(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt / 1000.0)
            self.t_s = msg.time_boot_ms / 1000.0
            self.x_m, self.y_m, self.z_m = float(x), float(y), float(z)
            self.vn, self.ve, self.vu = msg.vx / 100.0, msg.vy / 100.0, -msg.vz / 100.0
            self.heading_rad = math.radians(msg.hdg / 100.0) if msg.hdg != 65535 else self.yaw_rad
        elif t == "ATTITUDE":
            self.yaw_rad = float(msg.yaw) % (2 * math.pi) if math.isfinite(msg.yaw) else self.yaw_rad
            if not math.isfinite(self.heading_rad):  # a stack that leaves GLOBAL_POSITION_INT hdg unknown
                self.heading_rad = self.yaw_rad
        elif t == "HEARTBEAT":
            self.mode = int(msg.custom_mode)
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        elif t == "EXTENDED_SYS_STATE":
            self.landed = msg.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        elif t == "MISSION_CURRENT":
            self.mission_seq = int(msg.seq)

    def state(self) -> OwnState:
        return OwnState(
            self.t_s,
            self.x_m,
            self.y_m,
            self.z_m,
            self.ve,
            self.vn,
            self.vu,
            self.heading_rad,
            self.landed,
            self.resume_course_rad,
        )


class TrackCollector:
    """ADSB_VEHICLE messages since the last engine step, as one batch with their own timestamps."""

    def __init__(self, frame: Frame) -> None:
        self.frame = frame
        self._rows: list[tuple[float, ...]] = []
        self.stats: Counter[str] = Counter()

    def add(self, msg: Any, t_s: float) -> None:
        if msg.altitude_type != mavlink.ADSB_ALTITUDE_TYPE_GEOMETRIC:
            self.stats["pressure_altitude"] += 1
        if not msg.flags & mavlink.ADSB_FLAGS_VALID_COORDS:
            self.stats["no_coords"] += 1
            return
        if abs(msg.lat) > 900_000_000 or abs(msg.lon) > 1_800_000_000 or msg.heading > 36000:
            self.stats["out_of_range"] += 1
            return
        self._rows.append(
            (
                msg.ICAO_address,
                t_s - msg.tslc,
                msg.lat * 1e-7,
                msg.lon * 1e-7,
                msg.altitude / 1000.0,
                msg.hor_velocity / 100.0,
                math.radians(msg.heading / 100.0),
                msg.ver_velocity / 100.0,
                class_code(msg),
            )
        )

    def take(self) -> TrackBatch:
        if not self._rows:
            return TrackBatch.empty()
        a = np.array(self._rows)
        self._rows = []
        x, y, z = self.frame.to_local(a[:, 2], a[:, 3], a[:, 4])
        return TrackBatch.of(
            a[:, 0].astype(np.int64), a[:, 1], x, y, z, a[:, 5], a[:, 6], a[:, 7], a[:, 8].astype(np.int64)
        )
