"""Another address claiming the autopilot: an alert, never a takeover. Sans-IO like ``LinkWatch``: the
datagrams a link dropped as not its peer's, and monotonic seconds, in; alert texts and counts out.

A HEARTBEAT from another address with the autopilot's ids (system:1) is reported once per address a
minute, and at most IMPOSTOR_ALERTS_PER_MIN times a minute in all (a spoofer changing its source port
would otherwise put 20 CRITICAL lines a second on the ground station); the rest are counted, and the
next alert says how many addresses it held. At most FOREIGN_LOOKS_PER_S datagrams a second are
decoded: a flood from elsewhere costs little.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.mavlink.codec import Codec

M = mavlink
FOREIGN_LOOKS_PER_S = 20  # datagrams from other addresses looked into a second, for the impostor alert
IMPOSTOR_REPEAT_S = 60.0  # one alert an address a minute
IMPOSTOR_ALERTS_PER_MIN = 3  # and a few a minute in all: a spoofer changing source ports floods nobody
MAX_REMEMBERED = 64  # addresses remembered (pruned past a minute when full)


@dataclass(frozen=True)
class Looked:
    """What one datagram from another address made: alert texts to say, and whether this datagram began
    holding alerts back (the log says so once)."""

    alerts: tuple[str, ...] = ()
    began_holding: bool = False


@dataclass
class ImpostorGuard:
    codec: Codec = field(default_factory=lambda: Codec(1, M.MAV_COMP_ID_OBSTACLE_AVOIDANCE))  # decodes only
    #: counted in the daemon's stats: impostor_heartbeats, foreign_not_examined, impostor_alerts_held
    stats: Counter[str] = field(default_factory=Counter)
    _window_s: float = -math.inf
    _looks: int = 0
    _seen: dict[str, float] = field(default_factory=dict)  # address -> when it was last alerted on
    _alerts: list[float] = field(default_factory=list)  # when the alerts of the last minute went out
    _held: int = 0  # addresses seen since the last alert and not alerted on

    def look(self, data: bytes, addr: tuple[str, int], now_s: float, autopilot_system: int) -> Looked:
        if now_s - self._window_s >= 1.0:
            self._window_s, self._looks = now_s, 0
        if self._looks >= FOREIGN_LOOKS_PER_S:
            self.stats["foreign_not_examined"] += 1
            return Looked()
        self._looks += 1
        alerts: list[str] = []
        began = False
        for m in self.codec.decode(data):
            if (m.get_type() != "HEARTBEAT" or m.get_srcSystem() != autopilot_system
                    or m.get_srcComponent() != M.MAV_COMP_ID_AUTOPILOT1):  # fmt: skip
                continue
            self.stats["impostor_heartbeats"] += 1
            who = f"{addr[0]}:{addr[1]}"
            if now_s - self._seen.get(who, -math.inf) < IMPOSTOR_REPEAT_S:
                continue
            if len(self._seen) >= MAX_REMEMBERED:  # bounded: at most FOREIGN_LOOKS_PER_S new ones a second
                self._seen = {a: t for a, t in self._seen.items() if now_s - t < IMPOSTOR_REPEAT_S}
            self._seen[who] = now_s
            self._alerts = [t for t in self._alerts if now_s - t < 60.0]
            if len(self._alerts) >= IMPOSTOR_ALERTS_PER_MIN:
                self.stats["impostor_alerts_held"] += 1
                began |= self._held == 0
                self._held += 1
                continue
            self._alerts.append(now_s)
            held, self._held = self._held, 0
            text = f"another HEARTBEAT as the autopilot {autopilot_system}:1 from {who}: ignored"
            if held:
                text += f" ({held} other address(es) since the last alert)"
            alerts.append(text)
        return Looked(tuple(alerts), began)
