"""The daemon's side of the MAVLink mission protocol: upload the cleared route, and download
the autopilot's mission when the daemon (re)starts with the vehicle already flying it.

Sans-IO on the daemon's clock; a request that gets no answer is repeated (bounded), then the
transfer is given up and reported.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.mavlink.route_mission import RouteItem, item_message

M = mavlink
RETRY_S = 1.0
#: a step of a transfer (the count, an item, the last ACK) is asked again at most this often, counted
#: afresh at every step that goes through: over a link losing 20 % each way an exchange fails 36 % of
#: the time, and 9 failures in a row happen once in 10,000
MAX_RETRIES = 8
MAX_REFUSALS = 5  # an upload refused by the autopilot is tried again this many times
MAX_ITEMS = 1000  # a mission read back longer than this is no route of ours, nor anyone's sane one


class MissionClient:
    def __init__(self, mav: Any, target: tuple[int, int] = (1, 1)) -> None:
        self.mav = mav
        self.target = target
        self.items: list[RouteItem] = []  # the mission the autopilot flies, as far as the daemon knows
        self.state = "idle"  # idle | uploading | downloading | done | failed
        self._upload: list[RouteItem] = []
        self._count = 0
        self._last_s = 0.0
        self._retries = 0
        self._refusals = 0
        self._progress = 0
        self._last_msg: Any = None
        self.stats: Counter[str] = Counter()

    # ------------------------------------------------------------------ upload
    def upload(self, items: list[RouteItem], now_s: float) -> list[Any]:
        self._upload = list(items)
        self._refusals = 0
        self._progress = 0  # items asked for so far
        self.state = "uploading"
        return self._ask(self.mav.mission_count_encode(*self.target, len(items), 0), now_s)

    # ------------------------------------------------------------------ download
    def download(self, now_s: float) -> list[Any]:
        self.state = "downloading"
        self._count = 0  # until the autopilot's MISSION_COUNT: an item before it is unexpected
        self._got: list[RouteItem | None] = []
        return self._ask(self.mav.mission_request_list_encode(*self.target, 0), now_s)

    def _ask(self, msg: Any, now_s: float) -> list[Any]:
        self._last_msg, self._last_s, self._retries = msg, now_s, 0
        return [msg]

    def handle(self, msg: Any, now_s: float) -> tuple[list[Any], str | None]:
        """A mission-protocol message from the autopilot; returns (replies, "uploaded" / "downloaded" /
        "refused" (the upload, every time it was tried) / None)."""
        t = msg.get_type()
        if self.state == "uploading" and t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if not 0 <= msg.seq < len(self._upload):
                self.stats["bad_item_request"] += 1
                return [], None
            reply = item_message(self.mav, msg.seq, self._upload[msg.seq], self.target)
            if msg.seq >= self._progress:  # a step further: its own retries (a repeated request is not)
                self._progress, self._retries = msg.seq + 1, 0
            self._last_msg, self._last_s = reply, now_s  # no answer to it: sent again (poll)
            return [reply], None
        if self.state == "uploading" and t == "MISSION_ACK":
            if msg.type != M.MAV_MISSION_ACCEPTED:
                # ArduPilot answers NO_SPACE while its mission storage is still starting up: the whole
                # upload is tried again (poll re-sends the MISSION_COUNT), a bounded number of times.
                self.stats[f"upload_ack_{msg.type}"] += 1
                self._refusals += 1
                if self._refusals > MAX_REFUSALS:
                    self.state = "failed"
                    return [], "refused"
                self._last_msg, self._last_s = self.mav.mission_count_encode(*self.target, len(self._upload), 0), now_s
                return [], None
            self.items, self.state = self._upload, "done"
            return [], "uploaded"
        if self.state == "downloading" and t == "MISSION_COUNT":
            if msg.count > MAX_ITEMS:
                self.stats["bad_count"] += 1  # no route has that many: a corrupted or forged count
                return [], None
            self._count = int(msg.count)
            self._got = [None] * self._count
            if self._count == 0:
                self.items, self.state = [], "done"
                return [self.mav.mission_ack_encode(*self.target, M.MAV_MISSION_ACCEPTED, 0)], "downloaded"
            return self._ask(self.mav.mission_request_int_encode(*self.target, 0, 0), now_s), None
        if self.state == "downloading" and t == "MISSION_ITEM_INT":
            seq = int(msg.seq)
            if not 0 <= seq < len(self._got):
                self.stats["bad_item"] += 1
                return [], None
            self._got[seq] = RouteItem(int(msg.command), msg.x * 1e-7, msg.y * 1e-7, float(msg.z))
            missing = next((i for i, v in enumerate(self._got) if v is None), None)
            if missing is not None:
                return self._ask(self.mav.mission_request_int_encode(*self.target, missing, 0), now_s), None
            self.items = [v for v in self._got if v is not None]
            self.state = "done"
            return [self.mav.mission_ack_encode(*self.target, M.MAV_MISSION_ACCEPTED, 0)], "downloaded"
        self.stats[f"unexpected_{t}"] += 1
        return [], None

    def poll(self, now_s: float) -> tuple[list[Any], str | None]:
        if self.state not in ("uploading", "downloading") or now_s - self._last_s < RETRY_S:
            return [], None
        if self._retries >= MAX_RETRIES:
            failed, self.state = self.state, "failed"
            return [], f"mission {failed.removesuffix('ing')} gave up after {MAX_RETRIES} retries"
        self._retries += 1
        self._last_s = now_s
        self.stats["retries"] += 1
        return [self._last_msg], None
