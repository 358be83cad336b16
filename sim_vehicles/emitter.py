"""The detection sensor's MAVLink face: one ADSB_VEHICLE per track update, so every GCS draws it.

Class carrier (documented in docs/wire.md): ``emitter_type`` UAV (14) for drones, NO_INFO (0)
otherwise, and the callsign ``DRN#####`` / ``BRD#####`` / ``UNK#####`` (class prefix and track
id), which survives any GCS or router unchanged. Altitude is geometric (WGS84) AMSL.
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.core.inputs import TrackBatch
from uamcas_mav.geo.frame import Frame

PREFIX = {0: "UNK", 1: "DRN", 2: "BRD"}
FLAGS = (
    mavlink.ADSB_FLAGS_VALID_COORDS
    | mavlink.ADSB_FLAGS_VALID_ALTITUDE
    | mavlink.ADSB_FLAGS_VALID_HEADING
    | mavlink.ADSB_FLAGS_VALID_VELOCITY
    | mavlink.ADSB_FLAGS_VALID_CALLSIGN
    | mavlink.ADSB_FLAGS_SIMULATED
)


def callsign(class_code: int, track_id: int) -> str:
    return f"{PREFIX.get(class_code, 'UNK')}{track_id % 100000:05d}"


def adsb_messages(batch: TrackBatch, frame: Frame, mav: Any) -> list[Any]:
    if len(batch) == 0:
        return []
    lat, lon, alt = frame.to_geodetic(batch.x_m, batch.y_m, batch.z_m)
    out = []
    for k in range(len(batch)):
        code = int(batch.class_code[k])
        out.append(
            mav.adsb_vehicle_encode(
                int(batch.track_id[k]) & 0xFFFFFF,
                round(float(lat[k]) * 1e7),
                round(float(lon[k]) * 1e7),
                mavlink.ADSB_ALTITUDE_TYPE_GEOMETRIC,
                round(float(alt[k]) * 1000),
                round(math.degrees(float(batch.course_rad[k])) * 100) % 36000,
                min(round(float(batch.speed_m_s[k]) * 100), 65535),
                max(-32768, min(32767, round(float(batch.vz_m_s[k]) * 100))),
                callsign(code, int(batch.track_id[k])).encode(),
                mavlink.ADSB_EMITTER_TYPE_UAV if code == 1 else mavlink.ADSB_EMITTER_TYPE_NO_INFO,
                0,
                FLAGS,
                0,
            )
        )
    return out
