"""The MAVLink mission protocol (mission items, upload and download), sans-IO.

Upload: MISSION_COUNT -> MISSION_REQUEST_INT(0..n-1) <- MISSION_ITEM_INT -> MISSION_ACK.
Download: MISSION_REQUEST_LIST -> MISSION_COUNT; MISSION_REQUEST_INT(seq) -> MISSION_ITEM_INT.
ArduPilot's convention: item 0 is home — whatever is uploaded there is replaced by the home
position (frame GLOBAL, altitude AMSL), a download returns it, and it is never flown.
Only the plain mission (mission_type 0) is stored; fence and rally plans are answered
MAV_MISSION_UNSUPPORTED. Items are validated as they arrive: a NaN or out-of-range coordinate
on a navigation item is rejected with the matching MAV_MISSION_INVALID_PARAM* and the upload ends.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

MAX_ITEMS = 1000  # a larger mission is answered MAV_MISSION_NO_SPACE
UPLOAD_TIMEOUT_S = 5.0
NAV_COMMANDS_WITH_POSITION = {
    mavlink.MAV_CMD_NAV_WAYPOINT,
    mavlink.MAV_CMD_NAV_LAND,
    mavlink.MAV_CMD_NAV_VTOL_LAND,
    mavlink.MAV_CMD_NAV_LOITER_UNLIM,
}


@dataclass(frozen=True)
class MissionItem:
    seq: int
    frame: int
    command: int
    params: tuple[float, float, float, float]
    lat_deg: float
    lon_deg: float
    alt_m: float
    autocontinue: int = 1

    def to_msg(self, mav: Any, target_system: int, target_component: int) -> mavlink.MAVLink_message:
        return mav.mission_item_int_encode(
            target_system,
            target_component,
            self.seq,
            self.frame,
            self.command,
            0,
            self.autocontinue,
            *self.params,
            round(self.lat_deg * 1e7),
            round(self.lon_deg * 1e7),
            self.alt_m,
            0,
        )


class MissionStore:
    """Holds the mission and runs the item transfers. ``handle`` returns the messages to send."""

    def __init__(self, mav: Any) -> None:
        self._mav = mav
        self.items: list[MissionItem] = []
        self.current = 0
        self.version = 0  # bumped on every change, so the autopilot re-plans
        self._incoming: list[MissionItem] | None = None
        self._expected = 0
        self._last_rx_s = 0.0
        self._peer = (0, 0)
        self.home: tuple[float, float, float] | None = None  # lat, lon, alt AMSL: what item 0 becomes
        self.stats: Counter[str] = Counter()

    # ------------------------------------------------------------------ upload
    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> list[mavlink.MAVLink_message]:
        t = msg.get_type()
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if t == "MISSION_COUNT":
            return self._count(msg, peer, now_s)
        if t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return self._item(msg, peer, now_s)
        if t == "MISSION_REQUEST_LIST":
            if msg.mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
                return [self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, msg.mission_type)]
            return [self._mav.mission_count_encode(peer[0], peer[1], len(self.items), 0)]
        if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if msg.mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
                return [self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, msg.mission_type)]
            if not 0 <= msg.seq < len(self.items):
                return [self._ack(peer, mavlink.MAV_MISSION_INVALID_SEQUENCE)]
            return [self.items[msg.seq].to_msg(self._mav, *peer)]
        if t == "MISSION_CLEAR_ALL":
            if msg.mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
                return [self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, msg.mission_type)]
            self._replace([])
            return [self._ack(peer, mavlink.MAV_MISSION_ACCEPTED)]
        if t == "MISSION_SET_CURRENT":
            return self.set_current(msg.seq)
        if t == "MISSION_ACK":
            return []  # the end of a download
        return []

    def set_current(self, seq: int) -> list[mavlink.MAVLink_message]:
        if 0 <= seq < len(self.items):
            self.current = seq
            self.version += 1
        else:
            self.stats["bad_set_current"] += 1
        return [self.mission_current()]

    def mission_current(self) -> mavlink.MAVLink_message:
        return self._mav.mission_current_encode(self.current, max(len(self.items) - 1, 0))  # home excluded

    def tick(self, now_s: float) -> list[mavlink.MAVLink_message]:
        """Abort an upload that went silent, and re-request the item it waits for once."""
        if self._incoming is not None and now_s - self._last_rx_s > UPLOAD_TIMEOUT_S:
            self._incoming = None
            self.stats["upload_timeout"] += 1
            return [self._ack(self._peer, mavlink.MAV_MISSION_OPERATION_CANCELLED)]
        return []

    def _count(self, msg: Any, peer: tuple[int, int], now_s: float) -> list[mavlink.MAVLink_message]:
        if msg.mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
            return [self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, msg.mission_type)]
        if msg.count == 0:
            self._replace([])
            return [self._ack(peer, mavlink.MAV_MISSION_ACCEPTED)]
        if msg.count > MAX_ITEMS:
            self.stats["too_many_items"] += 1
            return [self._ack(peer, mavlink.MAV_MISSION_NO_SPACE)]
        self._incoming = []
        self._expected = msg.count
        self._peer = peer
        self._last_rx_s = now_s
        return [self._request(0)]

    def _item(self, msg: Any, peer: tuple[int, int], now_s: float) -> list[mavlink.MAVLink_message]:
        if self._incoming is None or peer != self._peer:
            self.stats["unexpected_item"] += 1
            return [self._ack(peer, mavlink.MAV_MISSION_DENIED)] if self._incoming is None else []
        if msg.seq != len(self._incoming):
            self.stats["out_of_sequence"] += 1
            return [self._request(len(self._incoming))]
        self._last_rx_s = now_s
        scale = 1e-7 if msg.get_type() == "MISSION_ITEM_INT" else 1.0
        item = MissionItem(
            msg.seq,
            msg.frame,
            msg.command,
            (msg.param1, msg.param2, msg.param3, msg.param4),
            msg.x * scale,
            msg.y * scale,
            float(msg.z),
            msg.autocontinue,
        )
        error = _validate(item)
        if error is not None:
            self._incoming = None
            self.stats["invalid_item"] += 1
            return [self._ack(peer, error)]
        self._incoming.append(item)
        if len(self._incoming) < self._expected:
            return [self._request(len(self._incoming))]
        self._replace(self._incoming)
        self._incoming = None
        return [self._ack(peer, mavlink.MAV_MISSION_ACCEPTED)]

    def _replace(self, items: list[MissionItem]) -> None:
        self.items = list(items)
        if self.items and self.home is not None:
            lat, lon, alt = self.home
            self.items[0] = MissionItem(0, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT, (0, 0, 0, 0),
                                        lat, lon, alt)  # fmt: skip
        self.current = 0
        self.version += 1

    def _request(self, seq: int) -> mavlink.MAVLink_message:
        return self._mav.mission_request_int_encode(self._peer[0], self._peer[1], seq, 0)

    def _ack(self, peer: tuple[int, int], result: int, mission_type: int = 0) -> mavlink.MAVLink_message:
        return self._mav.mission_ack_encode(peer[0], peer[1], result, mission_type)


def _validate(item: MissionItem) -> int | None:
    """Params 1-4 may be NaN (MAVLink: "use the default"); a position may not."""
    if item.command in NAV_COMMANDS_WITH_POSITION:
        if not (math.isfinite(item.lat_deg) and -90.0 <= item.lat_deg <= 90.0):
            return mavlink.MAV_MISSION_INVALID_PARAM5_X
        if not (math.isfinite(item.lon_deg) and -180.0 <= item.lon_deg <= 180.0):
            return mavlink.MAV_MISSION_INVALID_PARAM6_Y
        if not (math.isfinite(item.alt_m) and -1000.0 <= item.alt_m <= 20_000.0):
            return mavlink.MAV_MISSION_INVALID_PARAM7
    return None
