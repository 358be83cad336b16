"""The companion side of the lockstep handshake (see ``sim_vehicles.sitl``), as a small reference.

A companion answers every TIMESYNC(tc1=0, ts1) from the vehicle with TIMESYNC(tc1 != 0, ts1)
once it has handled what that step produced. ``EchoCompanion`` does only that, optionally
calling ``on_step(sim_time_s, link)`` first so that a test or benchmark can act at exact sim
times; the CAS daemon implements the same answer after its engine step.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.islands import Islands
from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.endpoint import parse_endpoint
from uamcas_mav.mavlink.peer import autopilot_rule
from uamcas_mav.mavlink.route_mission import item_message, route_mission, stack_mission
from uamcas_mav.mavlink.udp import UdpLink

OnStep = Callable[[float, UdpLink], None]


class EchoCompanion:
    def __init__(
        self,
        url: str,
        *,
        system: int = 1,
        component: int = 196,
        on_step: OnStep | None = None,
        on_message: Callable[[Any], None] | None = None,
    ) -> None:
        self.codec = Codec(system, component)
        self._on_step = on_step
        self._on_message = on_message
        self.link = UdpLink(parse_endpoint(url), self.codec, self._handle, "companion", peer_rule=autopilot_rule())
        self.steps = 0
        self._outbox: list[Any] = []
        self.last_sim_time_s = 0.0
        self.done = asyncio.Event()

    async def __aenter__(self) -> EchoCompanion:
        await self.link.__aenter__()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.link.__aexit__(*exc)

    def send_at_next_step(self, msg: Any) -> None:
        """Queue a message (a reply, say) to go out at the next step, before the answer: sent at
        once, the wall clock would decide which sim step the vehicle handles it in."""
        self._outbox.append(msg)

    def _handle(self, msg: Any, link: UdpLink) -> None:
        if msg.get_type() == "TIMESYNC" and msg.tc1 == 0 and msg.get_srcComponent() == 1:
            self.last_sim_time_s = msg.ts1 / 1e9
            if self._on_step is not None:
                self._on_step(self.last_sim_time_s, link)
            for out in self._outbox:
                link.send(out)
            self._outbox.clear()
            self.steps += 1
            link.send(self.codec.mav.timesync_encode(self.steps, msg.ts1))
        elif self._on_message is not None:
            self._on_message(msg)


class MissionStarter:
    """A companion that uploads a route as a mission at the first step, arms and starts it, then only
    acknowledges steps: the flight without UAM-CAS (``uamcas run --no-cas``) and the benchmarks."""

    def __init__(
        self,
        islands: Islands,
        route: str,
        url: str,
        start_at_s: float = 0.0,
        streams_hz: dict[int, float] | None = None,
    ) -> None:
        self.items = stack_mission(route_mission(islands.geography, route), "ardupilot")  # item 0: home
        self.start_at_s = start_at_s
        self.streams_hz = streams_hz or {}  # asked for at the first step (SET_MESSAGE_INTERVAL), as the daemon does
        self.sent_count = False
        self.started = False
        self.companion = EchoCompanion(url, on_step=self.on_step, on_message=self.on_message)

    def on_step(self, t: float, link: UdpLink) -> None:
        if self.companion.steps == 0:
            for msg_id, hz in self.streams_hz.items():
                link.send(link.codec.mav.command_long_encode(
                    1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e6 / hz, 0, 0, 0, 0, 0))  # fmt: skip
        if t >= self.start_at_s and not self.sent_count:
            self.sent_count = True
            link.send(link.codec.mav.mission_count_encode(1, 1, len(self.items), 0))

    def on_message(self, msg: Any) -> None:
        M = mavlink
        link = self.companion.link
        mav = link.codec.mav
        kind = msg.get_type()
        if kind == "MISSION_REQUEST_INT" and 0 <= msg.seq < len(self.items):
            self.companion.send_at_next_step(item_message(mav, msg.seq, self.items[msg.seq]))
        elif kind == "MISSION_ACK" and msg.type == M.MAV_MISSION_ACCEPTED and not self.started:
            self.started = True
            later = self.companion.send_at_next_step
            later(mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
            later(mav.command_long_encode(1, 1, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0))
