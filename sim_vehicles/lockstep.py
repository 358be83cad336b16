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

from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.endpoint import parse_endpoint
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
        self.link = UdpLink(parse_endpoint(url), self.codec, self._handle, "companion")
        self.steps = 0
        self.last_sim_time_s = 0.0
        self.done = asyncio.Event()

    async def __aenter__(self) -> EchoCompanion:
        await self.link.__aenter__()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.link.__aexit__(*exc)

    def _handle(self, msg: Any, link: UdpLink) -> None:
        if msg.get_type() == "TIMESYNC" and msg.tc1 == 0 and msg.get_srcComponent() == 1:
            self.last_sim_time_s = msg.ts1 / 1e9
            if self._on_step is not None:
                self._on_step(self.last_sim_time_s, link)
            self.steps += 1
            link.send(self.codec.mav.timesync_encode(self.steps, msg.ts1))
        elif self._on_message is not None:
            self._on_message(msg)
