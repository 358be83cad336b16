"""Wire to core: own state and tracks from MAVLink, in SI and the mission frame.

Altitude-datum policy (the most common bug in this field is mixing them): the core's z is
altitude above the take-off vertiport's elevation. Own state comes from GLOBAL_POSITION_INT
``alt`` (mm AMSL) — never ``relative_alt``, which is above *home* and changes meaning when home
moves; tracks come from ADSB_VEHICLE ``altitude`` when ``altitude_type`` is GEOMETRIC (WGS84,
treated as AMSL to within the local geoid undulation, constant over the mission area), and a
barometric (pressure) altitude is accepted only as AMSL on the standard atmosphere (counted).

Airborne or not (``OwnTracker.on_ground``), from what the stack offers: EXTENDED_SYS_STATE's
landed state where it comes (ArduPilot sends it only on request, PX4 unasked); otherwise
disarmed = on the ground, and armed = airborne once more than ``AIRBORNE_HEIGHT_M`` above the
nearest vertiport or climbing / sinking faster than ``AIRBORNE_VS_M_S``.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.core.inputs import FIELDS, OwnState, TrackBatch
from uamcas_mav.geo.frame import Frame

CLASS_OF_PREFIX = {"DRN": 1, "BRD": 2, "UNK": 0}
_FROM = {"autopilot": "from_autopilot", "traffic": "from_traffic"}  # the counters' keys, built once
AIRBORNE_HEIGHT_M = 5.0  # above the nearest vertiport's ground
AIRBORNE_VS_M_S = 1.0
FEW_TO_CONVERT = 8  # a batch of at most this many is converted point by point (TrackCollector.take)


def class_code(msg: Any) -> int:
    """The intruder class carried by the detection sensor (docs/sitl.md): callsign prefix, else emitter type."""
    prefix = msg.callsign[:3]  # pymavlink gives a str
    if prefix in CLASS_OF_PREFIX:
        return CLASS_OF_PREFIX[prefix]
    return 1 if msg.emitter_type == mavlink.ADSB_EMITTER_TYPE_UAV else 0


#: ``CLASS_OF_PREFIX`` for a callsign's raw bytes: pymavlink's text is the bytes up to the first NUL, as
#: ASCII with anything else replaced, so its first three characters are a prefix exactly when the first
#: three bytes are that prefix's
_CLASS_OF_RAW_PREFIX = {k.encode("ascii"): v for k, v in CLASS_OF_PREFIX.items()}
# ADSB_VEHICLE's values in wire order, as ``add_wire`` indexes a ``Row``'s values
assert tuple(mavlink.MAVLink_adsb_vehicle_message.ordered_fieldnames) == (
    "ICAO_address", "lat", "lon", "altitude", "heading", "hor_velocity", "ver_velocity", "flags", "squawk",
    "altitude_type", "callsign", "emitter_type", "tslc")  # fmt: skip


@dataclass
class OwnTracker:
    """The latest own state as the autopilot reports it."""

    frame: Frame
    #: (n, 3) vertiport positions in the frame (z: ground height above V1): heights are judged above
    #: the nearest one, since V2 lies 71 m above V1
    vertiports_m: np.ndarray | None = None
    t_s: float = math.nan
    lat_deg: float = math.nan  # as GLOBAL_POSITION_INT gave them (x, y: the same point in the frame)
    lon_deg: float = math.nan
    x_m: float = math.nan
    y_m: float = math.nan
    z_m: float = math.nan
    ve: float = math.nan
    vn: float = math.nan
    vu: float = math.nan
    heading_rad: float = math.nan
    mode: int = -1
    armed: bool = False
    landed_state: int | None = None  # EXTENDED_SYS_STATE, when the stack sends it
    mission_seq: int = -1  # MISSION_CURRENT.seq; -1 until one has come
    resume_seq: int = -1  # the mission item to rejoin at (the first not yet abeam); -1 until known
    mission_total: int | None = None  # MISSION_CURRENT.total (MAVLink 2 extension), when sent
    mission_id: int = 0  # MISSION_CURRENT.mission_id: changes with every new mission (0: not sent)
    prearm_ok: bool | None = None  # SYS_STATUS pre-arm check bit, where the stack reports it
    resume_course_rad: float | None = None

    yaw_rad: float = math.nan  # ATTITUDE: the heading's fallback
    rejected: int = 0  # own-state messages with coordinates off the globe (counted, not used)

    def update(self, msg: Any) -> None:
        t = msg.get_type()
        if t == "GLOBAL_POSITION_INT":
            if abs(msg.lat) > 900_000_000 or abs(msg.lon) > 1_800_000_000:
                self.rejected += 1
                return
            self.lat_deg, self.lon_deg = msg.lat * 1e-7, msg.lon * 1e-7
            self.x_m, self.y_m, self.z_m = self.frame.point_to_local(self.lat_deg, self.lon_deg, msg.alt / 1000.0)
            self.t_s = msg.time_boot_ms / 1000.0
            self.vn, self.ve, self.vu = msg.vx / 100.0, msg.vy / 100.0, -msg.vz / 100.0
            self.heading_rad = math.radians(msg.hdg / 100.0) if msg.hdg != 65535 else self.yaw_rad
        elif t == "ATTITUDE":
            self.yaw_rad = float(msg.yaw) % (2 * math.pi) if math.isfinite(msg.yaw) else self.yaw_rad
            if not math.isfinite(self.heading_rad):  # a stack that leaves GLOBAL_POSITION_INT hdg unknown
                self.heading_rad = self.yaw_rad
        elif t == "HEARTBEAT":
            self.mode = int(msg.custom_mode)
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        elif t == "SYS_STATUS":
            bit = mavlink.MAV_SYS_STATUS_PREARM_CHECK
            present = msg.onboard_control_sensors_present & bit
            self.prearm_ok = bool(msg.onboard_control_sensors_health & bit) if present else None
        elif t == "EXTENDED_SYS_STATE":
            known = msg.landed_state != mavlink.MAV_LANDED_STATE_UNDEFINED
            self.landed_state = int(msg.landed_state) if known else None
        elif t == "MISSION_CURRENT":
            self.mission_seq = int(msg.seq)
            total = getattr(msg, "total", 0)
            self.mission_total = int(total) if total not in (0, 65535) else self.mission_total
            self.mission_id = int(getattr(msg, "mission_id", 0) or 0)

    def height_above_ground_m(self) -> float:
        if self.vertiports_m is None or len(self.vertiports_m) == 0:
            return self.z_m
        d = np.hypot(self.vertiports_m[:, 0] - self.x_m, self.vertiports_m[:, 1] - self.y_m)
        return self.z_m - float(self.vertiports_m[int(np.argmin(d)), 2])

    @property
    def on_ground(self) -> bool:
        """The one judgement of airborne or not (module docstring)."""
        if not self.armed:
            return True
        if self.landed_state is not None:
            return self.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        if not math.isfinite(self.z_m):
            return True
        climbing = math.isfinite(self.vu) and abs(self.vu) > AIRBORNE_VS_M_S
        return self.height_above_ground_m() <= AIRBORNE_HEIGHT_M and not climbing

    @property
    def landed(self) -> bool:
        return self.on_ground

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
            self.on_ground,
            self.resume_course_rad,
        )


class TrackCollector:
    """ADSB_VEHICLE messages since the last engine step, as one batch with their own timestamps."""

    def __init__(self, frame: Frame) -> None:
        self.frame = frame
        self._rows: list[tuple[float, ...]] = []
        self.stats: Counter[str] = Counter()

    def add(self, msg: Any, t_s: float, source: str = "autopilot") -> None:
        """One report; ``source`` (the autopilot's forwarded traffic, or ``--traffic``) is counted. The
        same ICAO address from both sources is one track: the engine keeps the newest observation."""
        if self._admit(msg.altitude_type, msg.flags, msg.lat, msg.lon, msg.heading, source):
            # MAVLink units as they came: turned into SI for the whole batch at once in take()
            self._rows.append(
                (msg.ICAO_address, t_s - msg.tslc, msg.lat, msg.lon, msg.altitude, msg.hor_velocity, msg.heading,
                 msg.ver_velocity, class_code(msg))
            )  # fmt: skip

    def add_wire(self, w: tuple[Any, ...], t_s: float, source: str = "autopilot") -> None:
        """``add`` of a report as a ``Row``'s values (wire order, the callsign's raw bytes): the same row,
        the same counts (``tests/test_adsb_rows.py``), without a pymavlink message."""
        if self._admit(w[9], w[7], w[1], w[2], w[4], source):
            code = _CLASS_OF_RAW_PREFIX.get(w[10][:3])
            if code is None:
                code = 1 if w[11] == mavlink.ADSB_EMITTER_TYPE_UAV else 0
            self._rows.append((w[0], t_s - w[12], w[1], w[2], w[3], w[5], w[4], w[6], code))

    def _admit(self, altitude_type: int, flags: int, lat: int, lon: int, heading: int, source: str) -> bool:
        self.stats[_FROM.get(source) or f"from_{source}"] += 1
        if altitude_type != mavlink.ADSB_ALTITUDE_TYPE_GEOMETRIC:
            self.stats["pressure_altitude"] += 1
        if not flags & mavlink.ADSB_FLAGS_VALID_COORDS:
            self.stats["no_coords"] += 1
            return False
        if abs(lat) > 900_000_000 or abs(lon) > 1_800_000_000 or heading > 36000:
            self.stats["out_of_range"] += 1
            return False
        return True

    def take(self) -> TrackBatch:
        if not self._rows:
            return TrackBatch.empty()
        rows, self._rows = self._rows, []
        ids, fields = (self.fields_of_few if len(rows) <= FEW_TO_CONVERT else self.fields_of_many)(rows)
        return TrackBatch.of_fields(ids, fields, None)

    def fields_of_many(self, rows: list[tuple[float, ...]]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        a = np.array(rows, float).T  # one row per field, in the order of add()
        fields = np.empty((len(FIELDS), a.shape[1]))
        fields[0] = a[1]
        fields[1], fields[2], fields[3] = self.frame.to_local(a[2] * 1e-7, a[3] * 1e-7, a[4] / 1000.0)
        fields[4] = a[5] / 100.0
        fields[5] = np.radians(a[6] / 100.0)
        fields[6] = a[7] / 100.0
        fields[7] = a[8]  # class codes came as integers (class_code): nothing for of() to check
        return a[0].astype(np.int64), fields

    def fields_of_few(self, rows: list[tuple[float, ...]]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """``fields_of_many``'s numbers, bit for bit (tests/test_daemon_parts.py), in plain floats: the
        daemon steps per burst, and a burst's one or two reports cost a few numpy calls less this way
        (an encounter's first report among them: the decision's latency)."""
        to_local = self.frame.point_to_local
        cols = []
        for _, t, lat, lon, alt, hv, hd, vv, cc in rows:
            x, y, z = to_local(lat * 1e-7, lon * 1e-7, alt / 1000.0)
            cols.append((t, x, y, z, hv / 100.0, math.radians(hd / 100.0), vv / 100.0, cc))
        return np.array([r[0] for r in rows], np.int64), np.array(cols, float).T.copy()
