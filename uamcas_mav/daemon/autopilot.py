"""Who the autopilot is, and whether it is heard: the lock-on at its first HEARTBEAT (its system id is the
vehicle's; its flight stack's handler; the targets of the daemon's stream, parameter and mission
requests), the link watch on its HEARTBEATs, the daemon's own HEARTBEAT, and what the daemon says while
it waits for one. Returns what to send and what happened; the composition root says it."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.daemon import limits
from uamcas_mav.daemon.link_watch import LinkWatch
from uamcas_mav.daemon.mission_client import MissionClient
from uamcas_mav.daemon.params import ParamReader
from uamcas_mav.daemon.stacks import StackHandler, handler_for
from uamcas_mav.daemon.streams import StreamManager
from uamcas_mav.geo.frame import Frame
from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.link import Link
from uamcas_mav.mavlink.signing import timestamp_of
from uamcas_mav.mavlink.udp import UdpLink

M = mavlink


@dataclass(frozen=True)
class Heard:
    """An autopilot HEARTBEAT judged: another system's (ignored), the first (the lock-on), and the length
    of the outage it ends, if it ends one."""

    other_system: bool = False
    locked: bool = False
    outage_s: float | None = None


class AutopilotSession:
    def __init__(
        self,
        codec: Codec,
        frame: Frame,
        decel_m_s2: float,
        streams: StreamManager,
        params: ParamReader,
        missions: MissionClient,
    ) -> None:
        self.codec, self.frame, self.decel_m_s2 = codec, frame, decel_m_s2
        self.streams, self.params, self.missions = streams, params, missions
        self.watch = LinkWatch()
        self.system: int | None = None  # locked at the autopilot's first HEARTBEAT
        self.handler: StackHandler | None = None

    def heard(self, msg: Any, now_s: float) -> Heard:
        """An autopilot HEARTBEAT (component 1, an autopilot type) at ``now_s`` on the link's clock."""
        if self.system is not None and msg.get_srcSystem() != self.system:
            return Heard(other_system=True)
        outage = self.watch.heard(now_s)
        if self.handler is not None:
            return Heard(outage_s=outage)
        self.system = sysid = msg.get_srcSystem()
        self.codec.mav.srcSystem = sysid  # the companion is a component of the vehicle's system
        self.handler = handler_for(msg, self.codec.mav, self.frame, self.decel_m_s2)
        self.streams.target = self.params.target = self.missions.target = (sysid, msg.get_srcComponent())
        self.streams.unwanted = self.handler.unwanted_streams
        return Heard(locked=True, outage_s=outage)

    def requests(self, now_s: float, *, params: bool) -> list[Any]:
        """What the daemon asks for: the streams it needs (again after an outage: a reconnected port or a
        rebooted radio may have forgotten them) and, at the lock-on, the vehicle's speed parameters."""
        out = self.streams.start(now_s)
        if params:
            assert self.handler is not None
            out += self.params.read(limits.names(self.handler.limits), now_s)
        return out

    def own_heartbeat(self, traffic_codec: Codec | None, signing: bool) -> Any:
        """The companion's HEARTBEAT (1 Hz); signed, the signatures' timestamps follow the wall clock first
        (the protocol's rule)."""
        if signing:
            for codec in (self.codec, traffic_codec):
                if codec is not None:
                    codec.tick(timestamp_of(time.time()))
        return self.codec.mav.heartbeat_encode(
            M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE
        )

    def why_waiting(self, link: Link | None) -> str:
        """What the daemon waits for, and what came instead: from where, refused why (``mavlink/peer.py``),
        or frames its signature check dropped."""
        if isinstance(link, UdpLink) and link.peer is None and link.gate.refused:
            gate = link.gate
            hints = [h for reason, h in (("bad_signature", "is the key the vehicle's?"),
                                         ("unsigned", "--require-signing: is the vehicle signing?"))
                     if gate.counts[reason]]  # fmt: skip
            return gate.summary() + "".join(f"; {h}" for h in hints)
        v = self.codec.verifier
        if v is not None and v.counts["bad_signature"]:
            return f"{v.counts['bad_signature']} frames failed the signature check: is the key the vehicle's?"
        if v is not None and v.counts["unsigned_dropped"]:
            return f"{v.counts['unsigned_dropped']} unsigned frames dropped: --require-signing, is the vehicle signing?"
        return "is the autopilot sending to this address?"
