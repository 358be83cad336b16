"""The SITL runner: one simulated vehicle, its intruders and detection sensor, over MAVLink/UDP.

One explicit pipeline per physics step (BlueSky ``Traffic.update`` style): vehicle physics,
intruder truth, then the sensor at its own rate (ADSB_VEHICLE from component 156), then the
autopilot's telemetry streams. Time is one integer tick counter times ``dt_s``; real time is a
pacing policy on top (``speedup``), which reports overruns instead of silently lagging.

Routing (MAVLink): a message addressed to this vehicle (target system 1, component 0 or 1) is
consumed; every other message received on one link is forwarded to the others, so a GCS sees the
CAS daemon's STATUSTEXT and COLLISION and the daemon sees the GCS's commands to it.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import Counter
from contextlib import AsyncExitStack
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_vehicles.autopilot import Autopilot
from sim_vehicles.emitter import adsb_messages
from sim_vehicles.intruders import IntruderSet
from sim_vehicles.placement import intruder_specs
from sim_vehicles.sensor import SensorModel, sense
from uamcas_mav.islands import Islands
from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.endpoint import Endpoint
from uamcas_mav.mavlink.udp import UdpLink
from uamcas_mav.scenario import Scenario

SYSTEM = 1
AUTOPILOT_COMPONENT = 1
SENSOR_COMPONENT = mavlink.MAV_COMP_ID_ADSB


@dataclass
class TruthSample:
    t_s: float
    own: tuple[float, float, float]
    intruders: tuple[tuple[float, float, float], ...]


@dataclass
class SitlStats:
    steps: int = 0
    overruns: int = 0
    max_lag_s: float = 0.0
    routed: Counter[str] = field(default_factory=Counter)


class Sitl:
    def __init__(
        self,
        islands: Islands,
        scenario: Scenario,
        configuration: str,
        *,
        seed: int = 0,
        links: dict[str, Endpoint],
        speedup: float = 1.0,
        dt_s: float = 0.05,
    ) -> None:
        self.islands = islands
        self.scenario = scenario
        self.dt_s = dt_s
        self.speedup = speedup  # math.inf: as fast as the CPU allows
        self.rng = np.random.default_rng(seed)
        self.ap_codec = Codec(SYSTEM, AUTOPILOT_COMPONENT)
        self.sensor_codec = Codec(SYSTEM, SENSOR_COMPONENT)
        self.autopilot = Autopilot(islands, configuration, self.ap_codec._tx, system=SYSTEM)
        self.intruders = IntruderSet(intruder_specs(islands, scenario, configuration, scenario.departure_s))
        s = scenario.sensor
        self.sensor = SensorModel(s.range_m, s.rate_hz, s.position_sigma_m, s.velocity_sigma_m_s)
        self._sense_every = max(1, round(1.0 / (s.rate_hz * dt_s)))
        self._endpoints = links
        self.links: dict[str, UdpLink] = {}
        self.tick = 0
        self.truth: list[TruthSample] = []
        self.stats = SitlStats()

    @property
    def now_s(self) -> float:
        return self.tick * self.dt_s

    async def run(self, duration_s: float) -> None:
        async with AsyncExitStack() as stack:
            for name, ep in self._endpoints.items():
                codec = self.ap_codec  # decoding only; outgoing frames carry their own source ids
                self.links[name] = await stack.enter_async_context(UdpLink(ep, codec, self._on_message, name))
            start = time.monotonic()
            end_tick = round(duration_s / self.dt_s)
            while self.tick < end_tick:
                self.step()
                if math.isinf(self.speedup):
                    await asyncio.sleep(0)
                    continue
                target = start + self.now_s / self.speedup
                lag = time.monotonic() - target
                if lag > 0:
                    self.stats.overruns += lag > self.dt_s
                    self.stats.max_lag_s = max(self.stats.max_lag_s, lag)
                    await asyncio.sleep(0)
                else:
                    await asyncio.sleep(-lag)

    def step(self) -> None:
        """One physics step and everything due in it."""
        ap = self.autopilot
        ap.step(self.dt_s)
        self.tick += 1
        t = self.now_s
        own = ap.vehicle.own_state()
        self.intruders.step(t - self.dt_s, self.dt_s, own.position(), own.velocity())
        out = ap.telemetry(t)
        if self.tick % self._sense_every == 0:
            batch = sense(self.sensor, t, self.intruders, own.position(), self.rng)
            self._broadcast(
                adsb_messages(batch, self.islands.geography.frame, self.sensor_codec._tx), self.sensor_codec
            )
            self.truth.append(
                TruthSample(
                    t, (own.x_m, own.y_m, own.z_m), tuple(tuple(float(v) for v in p) for p in self.intruders.pos)
                )
            )
        if self.tick % round(1.0 / self.dt_s) == 0:
            hb = self.sensor_codec._tx.heartbeat_encode(
                mavlink.MAV_TYPE_ADSB, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
            )
            self._broadcast([hb], self.sensor_codec)
        self._broadcast(out, self.ap_codec)
        self.stats.steps += 1

    def _broadcast(self, msgs: list[Any], codec: Codec) -> None:
        for m in msgs:
            data = codec.encode(m)
            for link in self.links.values():
                link.send_bytes(data)

    def _on_message(self, msg: Any, link: UdpLink) -> None:
        target_sys = getattr(msg, "target_system", 0)
        target_comp = getattr(msg, "target_component", 0)
        for_us = target_sys in (0, SYSTEM) and target_comp in (0, AUTOPILOT_COMPONENT)
        if for_us:
            for reply in self.autopilot.handle(msg, self.now_s):
                link.send_bytes(self.ap_codec.encode(reply))
        if target_sys == SYSTEM and target_comp == AUTOPILOT_COMPONENT:
            return  # addressed to the autopilot alone: consumed
        raw = bytes(msg.get_msgbuf())
        for name, other in self.links.items():
            if other is not link:
                other.send_bytes(raw)
                self.stats.routed[f"{link.name}->{name}"] += 1
