"""The detection sensor's MAVLink face: one ADSB_VEHICLE per track update, so every GCS draws it.

Class carrier (documented in docs/wire.md): ``emitter_type`` UAV (14) for drones, NO_INFO (0)
otherwise, and the callsign ``DRN#####`` / ``BRD#####`` / ``UNK#####`` (class prefix and track
id), which survives any GCS or router unchanged. Altitude is geometric (WGS84) AMSL.
"""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.core.inputs import TrackBatch
from uamcas_mav.geo.frame import Frame
from uamcas_mav.mavlink.batch import FrameBatch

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


#: ADSB_VEHICLE frames built a batch at a time (``uamcas_mav.mavlink.batch``)
ADSB_BATCH = FrameBatch(mavlink.MAVLink_adsb_vehicle_message)
_DIGITS = 10 ** np.arange(4, -1, -1)
_PREFIX_BYTES = np.array([list(PREFIX.get(c, "UNK").encode()) for c in range(max(PREFIX) + 1)], np.uint8)


def adsb_payloads(batch: TrackBatch, frame: Frame) -> NDArray[np.void]:
    """The ADSB_VEHICLE payload of every track update, in wire layout (the one place the fields are
    mapped: MAVLink units, rounded half to even as Python's ``round``, clipped to their ranges)."""
    n = len(batch)
    p = ADSB_BATCH.empty(n)
    if n == 0:
        return p
    lat, lon, alt = frame.to_geodetic(batch.x_m, batch.y_m, batch.z_m)
    ids = batch.track_id
    code = batch.class_code.astype(np.int64)
    p["ICAO_address"] = ids & 0xFFFFFF
    p["lat"] = np.rint(np.asarray(lat) * 1e7)
    p["lon"] = np.rint(np.asarray(lon) * 1e7)
    p["altitude_type"] = mavlink.ADSB_ALTITUDE_TYPE_GEOMETRIC
    p["altitude"] = np.rint(np.asarray(alt) * 1000)
    p["heading"] = np.rint(np.degrees(batch.course_rad) * 100).astype(np.int64) % 36000
    p["hor_velocity"] = np.minimum(np.rint(batch.speed_m_s * 100), 65535)
    p["ver_velocity"] = np.minimum(np.maximum(np.rint(batch.vz_m_s * 100), -32768), 32767)  # np.clip: 4x slower
    sign = p["callsign"]
    sign[:, :3] = _PREFIX_BYTES[np.where((code >= 0) & (code < len(_PREFIX_BYTES)), code, 0)]
    sign[:, 3:8] = (ids[:, None] % 100000) // _DIGITS % 10 + ord("0")
    p["emitter_type"] = np.where(code == 1, mavlink.ADSB_EMITTER_TYPE_UAV, mavlink.ADSB_EMITTER_TYPE_NO_INFO)
    p["flags"] = FLAGS
    return p


#: Sweeps of fewer reports than this are packed report by report (``adsb_rows``): in lockstep a sweep holds
#: a handful, where the ~20 array calls of ``adsb_payloads`` cost ~100 us whatever their length
FEW_TO_PACK = 16
_ROW = mavlink.MAVLink_adsb_vehicle_message.unpacker  # the payload's wire layout
# the same layout cut in two: what moves every sweep (ICAO address, lat, lon, altitude: the first 16
# bytes) and what changes only with a track's velocity or class (heading ... tslc)
_HEAD, _TAIL = struct.Struct("<Iiii"), struct.Struct("<HHhHHB9sBB")
assert _HEAD.size + _TAIL.size == _ROW.size and _ROW.format.lstrip("<") == "Iiii" + _TAIL.format.lstrip("<")
_CALLSIGN_PREFIX = [PREFIX.get(c, "UNK") for c in range(len(_PREFIX_BYTES))]
#: ``adsb_rows``' tails kept at most (a bird reacting changes its velocity every sweep: a new tail each)
TAILS_KEPT = 4096


def adsb_rows(batch: TrackBatch, frame: Frame, tails: dict[tuple[Any, ...], bytes] | None = None) -> bytes | None:
    """``adsb_payloads(batch, frame).tobytes()`` in plain Python, report by report: the same
    arithmetic (numpy's ``rint`` is Python's ``round``, half to even), bit for bit
    (``tests/test_batch_encoder.py``). None where a value does not fit its field (a NaN, a negative
    speed): numpy's casts of those are what the array path gives, and it gives them.

    ``tails``: a caller's dict that keeps each report's last 22 bytes between sweeps, keyed by the
    values they are made of (track id, speed, course, climb, class): a track flying straight repacks
    only its position (a lockstep sweep of ten reports, ~100 us, is mostly that packing)."""
    f = batch.fields
    if len(batch) <= 2:  # a point at a time (7 us each) beats one array call (20 us) for one or two
        geo = [frame.point_to_geodetic(x, y, z) for x, y, z in zip(*(f[k].tolist() for k in (1, 2, 3)), strict=True)]
    else:
        geo = list(zip(*(a.tolist() for a in frame.to_geodetic(f[1], f[2], f[3])), strict=True))
    out = []
    if tails is not None and len(tails) > TAILS_KEPT:
        tails.clear()
    try:
        for tid, (lat, lon, alt), speed, course, vz, code_f in zip(
            batch.track_id.tolist(), geo, *(f[k].tolist() for k in range(4, 8)), strict=True
        ):
            key = (tid, speed, course, vz, code_f)
            tail = None if tails is None else tails.get(key)
            if tail is None:
                code = int(code_f)
                prefix = _CALLSIGN_PREFIX[code] if 0 <= code < len(_CALLSIGN_PREFIX) else _CALLSIGN_PREFIX[0]
                tail = _TAIL.pack(
                    round(math.degrees(course) * 100) % 36000, min(round(speed * 100), 65535),
                    min(max(round(vz * 100), -32768), 32767), FLAGS, 0, mavlink.ADSB_ALTITUDE_TYPE_GEOMETRIC,
                    f"{prefix}{tid % 100000:05d}".encode(),
                    mavlink.ADSB_EMITTER_TYPE_UAV if code == 1 else mavlink.ADSB_EMITTER_TYPE_NO_INFO, 0,
                )  # fmt: skip
                if tails is not None:
                    tails[key] = tail
            out.append(_HEAD.pack(tid & 0xFFFFFF, round(lat * 1e7), round(lon * 1e7), round(alt * 1000)) + tail)
    except (ValueError, OverflowError, struct.error):  # NaN, infinity, a value beyond its field
        return None
    return b"".join(out)


def adsb_frames(
    batch: TrackBatch, frame: Frame, mav: Any, tails: dict[tuple[Any, ...], bytes] | None = None
) -> tuple[bytes, NDArray[np.int64]]:
    """Every update's ADSB_VEHICLE frame from the sender ``mav``, concatenated, with each frame's end
    (``tails``: as ``adsb_rows``')."""
    if len(batch) < FEW_TO_PACK:
        rows = adsb_rows(batch, frame, tails)
        if rows is not None:
            return ADSB_BATCH.encode_rows(rows, mav)
    return ADSB_BATCH.encode(adsb_payloads(batch, frame), mav)


def adsb_messages(batch: TrackBatch, frame: Frame, mav: Any) -> list[Any]:
    """The same reports as pymavlink messages (a caller that sends them one by one, or signs them)."""
    return [
        mav.adsb_vehicle_encode(
            int(r["ICAO_address"]), int(r["lat"]), int(r["lon"]), int(r["altitude_type"]), int(r["altitude"]),
            int(r["heading"]), int(r["hor_velocity"]), int(r["ver_velocity"]), bytes(r["callsign"]).rstrip(b"\0"),
            int(r["emitter_type"]), int(r["tslc"]), int(r["flags"]), int(r["squawk"]),
        )
        for r in adsb_payloads(batch, frame)
    ]
