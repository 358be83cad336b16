"""Who may become a ``udpin`` link's peer: the address that first sends a frame the link's rule takes.

A ``udpin`` link answers one address. Taking the first sender for it let one datagram from anyone
(``hello``, a frame that fails the signature) blind the CAS to its autopilot for good. So the peer is
earned: until an address sends a whole MAVLink frame that (with a key) verifies and that the rule
accepts — for the daemon, a HEARTBEAT from an autopilot component — every datagram is judged here,
refused and counted by reason, and nothing of it reaches the link's handler. Sans-IO: datagrams and
the time in, verdicts and counts out; the link (``mavlink/udp.py``) owns the socket.

Without signing, a well-formed autopilot HEARTBEAT sent before the autopilot's still wins: only a key
tells them apart (docs/security.md).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.signing import Verifier, frames

M = mavlink
#: full looks (signature, decode) at one address's candidate frames (the rule's ids: the daemon's, HEARTBEAT)
#: a second before it earns the peer: a flood of them from one address costs little, and never the budget
#: of another address (the autopilot's); the header and CRC of every frame are read whatever the rate
LOOKS_PER_ADDRESS_S = 50
MAX_ADDRESSES = 256  # remembered at once for the waiting line (the counts by reason are kept whole)
#: an address refused this long and still not the peer is a stranger (an autopilot's first datagrams may
#: come before its HEARTBEAT: PX4 sends a dozen streams, its HEARTBEAT at 1 Hz among them)
STRANGER_GRACE_S = 2.0
ALERT_EVERY_S = 60.0  # one stranger alert a link a minute at most
#: the reasons a datagram is refused, in the order the waiting line names them
REASONS = ("not_mavlink", "unsigned", "bad_signature", "replay", "stale_stream", "not_examined")
_SAY = {
    "not_mavlink": "{n} datagram{s} not MAVLink",
    "unsigned": "{n} unsigned datagram{s}",
    "bad_signature": "{n} datagram{s} failing the signature",
    "replay": "{n} replayed datagram{s}",
    "stale_stream": "{n} datagram{s} signed over a minute ago",
    "not_examined": "{n} datagram{s} past the {LOOKS_PER_ADDRESS_S} looks an address a second",
}
_VERDICT = {"unsigned_dropped": "unsigned", "bad_length": "bad_signature"}  # Verifier's verdicts, as refused


@dataclass(frozen=True)
class PeerRule:
    """What earns the peer: a frame of one of ``ids`` (header bytes, looked at before any decode) that
    ``accepts`` once decoded. ``refusal`` counts the well-formed datagrams without one; ``wants`` and
    ``refused`` name them in the waiting line."""

    wants: str  # "autopilot": "...; no autopilot yet"
    refusal: str  # "not_autopilot"
    refused: str  # "datagram{s} without an autopilot HEARTBEAT"
    ids: frozenset[int]
    accepts: Callable[[Any], bool]


def autopilot_rule(system: Callable[[], int | None] = lambda: None) -> PeerRule:
    """The daemon's (and the emitter's) rule: a HEARTBEAT from component 1 of an autopilot type — the lock-on's
    own test — and, once the daemon knows its vehicle (``system()``), from that system."""

    def accepts(m: Any) -> bool:
        locked = system()
        return (m.autopilot != M.MAV_AUTOPILOT_INVALID and m.get_srcComponent() == M.MAV_COMP_ID_AUTOPILOT1
                and (locked is None or m.get_srcSystem() == locked))  # fmt: skip

    return PeerRule("autopilot", "not_autopilot", "datagram{s} without an autopilot HEARTBEAT",
                    frozenset({M.MAVLINK_MSG_ID_HEARTBEAT}), accepts)  # fmt: skip


#: a vehicle's udpin links (the SITL's, an emitter's output): a ground station, an API client or a
#: companion announces itself with a HEARTBEAT (QGroundControl, MAVSDK, MAVProxy and the daemon do)
ANY_HEARTBEAT = PeerRule("HEARTBEAT", "no_heartbeat", "datagram{s} without a HEARTBEAT",
                         frozenset({M.MAVLINK_MSG_ID_HEARTBEAT}), lambda m: True)  # fmt: skip
#: a detection sensor wired to the daemon (``--traffic``): it may send its reports and no HEARTBEAT
SENSOR = PeerRule("sensor", "not_sensor", "datagram{s} without a HEARTBEAT or ADSB_VEHICLE",
                  frozenset({M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_ADSB_VEHICLE}), lambda m: True)  # fmt: skip


class PeerGate:
    """``judge(datagram, address, now_s)``: None when the datagram earns the peer, else why not (counted
    in ``counts`` and per address). ``verifier``: the link's own (read, never moved: a stranger's frame
    cannot make the autopilot's next one look like a replay); None without a key."""

    def __init__(self, rule: PeerRule, verifier: Callable[[], Verifier | None] = lambda: None) -> None:
        self.rule = rule
        self._verifier = verifier
        self._codec = Codec(255, 0)  # decodes candidate frames only
        self.counts: Counter[str] = Counter()
        self.by_address: dict[tuple[str, int], Counter[str]] = {}
        self.first_s: dict[tuple[str, int], float] = {}  # when each address was first refused
        self.addresses_seen = 0
        self._alerted_s, self._alerted_n = -float("inf"), 0
        self._window_s = -1.0
        self._looks: Counter[tuple[str, int]] = Counter()

    def judge(self, datagram: bytes, addr: tuple[str, int], now_s: float) -> str | None:
        if now_s - self._window_s >= 1.0:
            self._window_s = now_s
            self._looks.clear()
        whole, _ = frames(datagram)
        well_formed = False  # a frame with a good CRC: the datagram is MAVLink
        why: str | None = None  # the last candidate's refusal (the signature's, or its looks spent)
        ids, verifier = self.rule.ids, self._verifier()
        for frame in whole:  # the header and the CRC of every frame: cheap, so never bounded
            msgid = frame[5] if frame[0] == M.PROTOCOL_MARKER_V1 else frame[7] | frame[8] << 8 | frame[9] << 16
            if not _well_formed(frame, msgid):
                continue
            well_formed = True
            if msgid not in ids:
                continue
            if self._looks[addr] >= LOOKS_PER_ADDRESS_S:  # the signature and the decode: bounded an address
                why = "not_examined"
                break
            self._looks[addr] += 1
            if verifier is not None and (v := verifier.check(frame)) not in ("signed", "unsigned"):
                why = _VERDICT.get(v, v)
                continue
            msgs = self._codec.decode(frame)
            if msgs and self.rule.accepts(msgs[0]):
                return None
        reason = why or (self.rule.refusal if well_formed else "not_mavlink")
        return self._refused(reason, addr, now_s)

    def _refused(self, reason: str, addr: tuple[str, int], now_s: float) -> str:
        self.counts[reason] += 1
        seen = self.by_address.get(addr)
        if seen is None:
            self.addresses_seen += 1
            if len(self.by_address) < MAX_ADDRESSES:
                self.by_address[addr] = seen = Counter()
                self.first_s[addr] = now_s
        if seen is not None:
            seen[reason] += 1
        return reason

    @property
    def refused(self) -> int:
        return sum(self.counts.values())

    def summary(self) -> str:
        """The waiting line: "2 addresses sent 1 datagram not MAVLink, 30 frames failing the signature
        (127.0.0.1:40001, 127.0.0.1:40002); no autopilot yet"."""
        if not self.counts:
            return f"nothing arrived; no {self.rule.wants} yet"
        return f"{self._describe(self.by_address, self.addresses_seen)}; no {self.rule.wants} yet"

    def strangers(self, peer: tuple[str, int] | None, now_s: float) -> dict[tuple[str, int], Counter[str]]:
        """The addresses refused at least STRANGER_GRACE_S ago that are not the peer now."""
        return {a: c for a, c in self.by_address.items()
                if a != peer and now_s - self.first_s[a] >= STRANGER_GRACE_S}  # fmt: skip

    def before(self, peer: tuple[str, int] | None) -> str | None:
        """What the addresses other than the peer sent before it was earned, grace or not (``uamcas
        doctor``'s look, after the fact); None when nobody else sent anything."""
        found = {a: c for a, c in self.by_address.items() if a != peer}
        return f"before the {self.rule.wants}, {self._describe(found, len(found))}" if found else None

    def alert(self, peer: tuple[str, int] | None, now_s: float) -> str | None:
        """A stranger alert's text, when strangers sent more since the last one and ALERT_EVERY_S has
        passed; else None. Polled (the daemon's 1 Hz housekeeping), so the grace can pass in silence."""
        found = self.strangers(peer, now_s)
        n = sum(sum(c.values()) for c in found.values())
        if n <= self._alerted_n or now_s - self._alerted_s < ALERT_EVERY_S:
            return None
        self._alerted_s, self._alerted_n = now_s, n
        return f"before the {self.rule.wants}, {self._describe(found, len(found))}"

    def _describe(self, by: dict[tuple[str, int], Counter[str]], addresses: int) -> str:
        counts: Counter[str] = Counter()
        for c in by.values():
            counts.update(c)
        if len(by) == len(self.by_address):
            counts = self.counts  # the whole count, past the addresses remembered too
        order = (*REASONS[:-1], self.rule.refusal, REASONS[-1])
        parts = []
        for reason in order:
            n = counts.get(reason, 0)
            if n:
                parts.append(
                    _SAY.get(reason, "{n} " + self.rule.refused).format(
                        n=n, s="" if n == 1 else "s", LOOKS_PER_ADDRESS_S=LOOKS_PER_ADDRESS_S
                    )
                )
        where = [f"{host}:{port}" for host, port in list(by)[:3]] + (["..."] if len(by) > 3 else [])
        return f"{addresses} address{'' if addresses == 1 else 'es'} sent {', '.join(parts)} ({', '.join(where)})"


def _well_formed(frame: bytes, msgid: int) -> bool:
    """A frame of a message this dialect knows, its CRC good (the X.25 over the header after the start
    byte, the payload and the message's CRC_EXTRA)."""
    cls = M.mavlink_map.get(msgid)
    if cls is None:
        return False
    v2 = frame[0] == M.PROTOCOL_MARKER_V2
    crc_at = (10 if v2 else 6) + frame[1]
    crc = frame[crc_at] | frame[crc_at + 1] << 8
    return mcrf4xx(frame[1:crc_at] + bytes([cls.crc_extra]), 0xFFFF) == crc
