"""The stream manager: the daemon asks the autopilot for every message it uses, checks the answers,
falls back where a stack does not support the request, and asks again when a stream stops.

A stock telemetry port (ArduPilot's SERIALn, and the built-in SITL's CAS link) sends HEARTBEAT and
little else until a client asks, and EXTENDED_SYS_STATE / ADSB_VEHICLE only on request — so a
companion that does not ask is blind. Sans-IO on the daemon's timer clock:

- ``start(now)`` (on acquiring the autopilot, after a reconnect, after a reboot) queues one
  MAV_CMD_SET_MESSAGE_INTERVAL per wanted message and a MAV_CMD_REQUEST_MESSAGE for HOME_POSITION;
  the requests go out **one at a time**, because a COMMAND_ACK does not say which message it is for;
- ACCEPTED: requested. UNSUPPORTED (or no answer after ``MAX_ATTEMPTS``): fall back to the message's
  REQUEST_DATA_STREAM group, which has no ACK. DENIED / FAILED: the stack will not send it (ADS-B
  on an autopilot with no receiver configured, say) — recorded, not retried;
- ``seen(msg_id, now)`` for every message received; a requested periodic stream not seen for
  ``max(STALE_PERIODS x period, STALE_MIN_S)`` is requested again (at most every ``REREQUEST_S``).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

M = mavlink
ACK_TIMEOUT_S = 1.0
MAX_ATTEMPTS = 3
STALE_PERIODS = 5.0
STALE_MIN_S = 3.0
REREQUEST_S = 5.0


@dataclass(frozen=True)
class Wanted:
    msg_id: int
    rate_hz: float
    group: int | None  # the REQUEST_DATA_STREAM group carrying it (ArduPilot's grouping), None: no fallback
    periodic: bool = True  # False: sent only when there is something to send (traffic): never "stale"

    @property
    def name(self) -> str:
        return M.mavlink_map[self.msg_id].msgname


#: What the daemon uses, at the rate it needs it (docs/daemon.md, "Streams").
WANTED: tuple[Wanted, ...] = (
    Wanted(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 10.0, M.MAV_DATA_STREAM_POSITION),
    Wanted(M.MAVLINK_MSG_ID_ATTITUDE, 10.0, M.MAV_DATA_STREAM_EXTRA1),
    Wanted(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1.0, None),
    Wanted(M.MAVLINK_MSG_ID_MISSION_CURRENT, 1.0, M.MAV_DATA_STREAM_EXTENDED_STATUS),
    Wanted(M.MAVLINK_MSG_ID_SYS_STATUS, 1.0, M.MAV_DATA_STREAM_EXTENDED_STATUS),
    Wanted(M.MAVLINK_MSG_ID_ADSB_VEHICLE, 10.0, None, periodic=False),
)
OWN_STATE = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT


@dataclass
class StreamState:
    want: Wanted
    state: str = "pending"  # pending | requested | data_stream | denied | no_answer
    attempts: int = 0
    last_seen_s: float | None = None
    received: int = 0
    requested_s: float = 0.0

    def rerequest_due(self, now_s: float) -> bool:
        """A stopped stream is asked for again at most every REREQUEST_S."""
        return now_s - self.requested_s >= REREQUEST_S


class StreamManager:
    def __init__(self, mav: Any, target: tuple[int, int] = (1, 1), wanted: tuple[Wanted, ...] = WANTED) -> None:
        self.mav = mav
        self.target = target
        self.streams = {w.msg_id: StreamState(w) for w in wanted}
        #: streams a stack sends unasked that the daemon does not use, turned off first (interval -1):
        #: PX4's onboard link sends ~550 messages per sim second, and at 10x that flood delays the
        #: daemon's mission-protocol replies past PX4's own time-outs
        self.unwanted: tuple[int, ...] = ()
        self._queue: list[int] = []  # message ids waiting for their request (-1: HOME_POSITION once)
        self._inflight: tuple[int, float] | None = None  # (message id, sent at)
        self._groups_requested: set[int] = set()
        self.started_s: float | None = None
        self.stats: Counter[str] = Counter()

    # ------------------------------------------------------------------ requests
    def start(self, now_s: float) -> list[Any]:
        """Ask for everything (again): first contact, a reconnect, a reboot."""
        self._queue = [*(-2 - m for m in self.unwanted), *self.streams, -1]
        self.started_s = now_s
        self._inflight = None
        self._groups_requested.clear()
        for s in self.streams.values():
            s.state, s.attempts = "pending", 0
        self.stats["starts"] += 1
        return self._next(now_s)

    def _next(self, now_s: float) -> list[Any]:
        if self._inflight is not None or not self._queue:
            return []
        msg_id = self._queue[0]
        self._inflight = (msg_id, now_s)
        if msg_id == -1:
            return [self._command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION, 0)]
        if msg_id <= -2:  # an unwanted stream: off
            self.stats["unwanted_off_requests"] += 1
            return [self._command(M.MAV_CMD_SET_MESSAGE_INTERVAL, -2 - msg_id, -1)]
        s = self.streams[msg_id]
        s.attempts += 1
        s.requested_s = now_s
        self.stats["interval_requests"] += 1
        interval_us = 1e6 / s.want.rate_hz
        return [self._command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us, confirmation=s.attempts - 1)]

    def _command(self, cmd: int, p1: float, p2: float, confirmation: int = 0) -> Any:
        return self.mav.command_long_encode(*self.target, cmd, confirmation, p1, p2, 0, 0, 0, 0, 0)

    def on_ack(self, command: int, result: int, now_s: float) -> tuple[bool, list[Any]]:
        """A COMMAND_ACK; returns (it was ours, messages to send)."""
        if command not in (M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_REQUEST_MESSAGE) or self._inflight is None:
            return False, []
        msg_id, _ = self._inflight
        if (msg_id == -1) != (command == M.MAV_CMD_REQUEST_MESSAGE) and msg_id > -2:
            self.stats["ack_unmatched"] += 1
            return True, []
        if result == M.MAV_RESULT_IN_PROGRESS:
            return True, []
        self._inflight = None
        self._queue.pop(0)
        if msg_id == -1:
            self.stats["home_requested" if result == M.MAV_RESULT_ACCEPTED else "home_refused"] += 1
            return True, self._next(now_s)
        if msg_id <= -2:
            self.stats["unwanted_off" if result == M.MAV_RESULT_ACCEPTED else "unwanted_refused"] += 1
            return True, self._next(now_s)
        s = self.streams[msg_id]
        out: list[Any] = []
        if result == M.MAV_RESULT_ACCEPTED:
            s.state = "requested"
        elif result == M.MAV_RESULT_UNSUPPORTED:
            out = self._fallback(s)
        else:
            s.state = "denied"
            self.stats[f"denied_{s.want.name}"] += 1
        return True, out + self._next(now_s)

    def _fallback(self, s: StreamState) -> list[Any]:
        """REQUEST_DATA_STREAM (no ACK): the older protocol, which every ArduPilot and PX4 still takes."""
        if s.want.group is None:
            s.state = "no_answer" if s.state == "pending" else s.state
            return []
        s.state = "data_stream"
        if s.want.group in self._groups_requested:
            return []
        self._groups_requested.add(s.want.group)
        self.stats["data_stream_requests"] += 1
        return [self.mav.request_data_stream_encode(*self.target, s.want.group, round(s.want.rate_hz), 1)]

    def poll(self, now_s: float) -> list[Any]:
        """Time-outs of the request in flight; streams that stopped are asked for again."""
        out: list[Any] = []
        if self._inflight is not None and now_s - self._inflight[1] >= ACK_TIMEOUT_S:
            msg_id, _ = self._inflight
            self._inflight = None
            self.stats["ack_timeout"] += 1
            if msg_id < 0 or self.streams[msg_id].attempts >= MAX_ATTEMPTS:
                self._queue.pop(0)
                if msg_id >= 0:
                    out += self._fallback(self.streams[msg_id])
            out += self._next(now_s)
        for s in self.streams.values():
            periodic = s.want.periodic
            if periodic and s.state in ("requested", "data_stream") and self.stale(s, now_s) and s.rerequest_due(now_s):
                self.stats[f"rerequested_{s.want.name}"] += 1
                s.state, s.attempts = "pending", 0
                s.requested_s = now_s
                if s.want.msg_id not in self._queue:
                    self._queue.append(s.want.msg_id)
                    self._groups_requested.discard(s.want.group or -1)
        return out + self._next(now_s)

    # ------------------------------------------------------------------ what arrives
    def seen(self, msg_id: int, now_s: float) -> None:
        s = self.streams.get(msg_id)
        if s is not None:
            s.last_seen_s = now_s
            s.received += 1

    def stale(self, s: StreamState, now_s: float) -> bool:
        limit = max(STALE_PERIODS / s.want.rate_hz, STALE_MIN_S)
        last = s.last_seen_s if s.last_seen_s is not None else s.requested_s
        return now_s - last > limit

    def age_s(self, msg_id: int, now_s: float) -> float | None:
        last = self.streams[msg_id].last_seen_s
        return None if last is None else now_s - last

    def live(self, now_s: float) -> dict[str, bool]:
        """Periodic streams: seen lately. Traffic: has come at all (it flows only while there is some)."""
        return {
            s.want.name: s.last_seen_s is not None and (not s.want.periodic or not self.stale(s, now_s))
            for s in self.streams.values()
        }

    def report(self, now_s: float) -> dict[str, dict[str, Any]]:
        """For stats.json and MQTT: per stream, how it was asked for, whether it flows, how much came."""
        live = self.live(now_s)
        return {
            s.want.name: {"request": s.state, "live": live[s.want.name], "received": s.received,
                          "rate_hz": s.want.rate_hz}
            for s in self.streams.values()
        }  # fmt: skip

