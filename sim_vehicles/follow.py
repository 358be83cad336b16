"""Intruders for a vehicle we do not simulate: the scenario's encounters placed relative to a real
flight (ArduPilot or PX4 SITL, or a real aircraft), sans-IO. ``uamcas emit`` is its adapter.

The built-in SITL knows its ownship's whole flight in advance and places an encounter intruder
so that it meets the ownship's *reference* flight at the conflict location. A real flight has
its own speeds, so here the meeting is planned from the flight as it goes: at each own-state
update, the time to go to the location is the distance left along the route (the ownship's
projection on the route polyline to the location's) over the current ground speed. When it
drops to the encounter's ``lead_s`` (or at the first update that finds it shorter), the intruder
appears on its course, so far back from the meeting point that it arrives there at that time —
the same location, direction, miss distance and speed as in the SITL. From then on it flies its
behaviour (``sim_vehicles.intruders``: predictable, unpredictable, bird reactions), seeded. The
time to go is an estimate (turns and speed changes before the meeting move it), so the meeting
point is exact and the meeting time is not: a head-on encounter still meets on the route.

Explicit and CSV placements keep their absolute times, on the autopilot's clock (seconds since
its boot).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim_vehicles.intruders import BEHAVIOURS, IntruderSet, IntruderSpec
from sim_vehicles.placement import DIRECTION_OFFSET_RAD, intruder_specs
from sim_vehicles.sensor import DetectionSensor
from uamcas_mav.core.inputs import TrackBatch
from uamcas_mav.geo.polyline import along_track_m
from uamcas_mav.islands import Islands
from uamcas_mav.scenario import Encounter, Scenario

PASSED_M = 3000.0  # an intruder this far and opening is past
MIN_SPEED_M_S = 3.0  # below this the time to go is not estimated (climbing at the vertiport, hovering)


@dataclass
class PendingEncounter:
    index: int  # in the intruder set
    meet_xy: NDArray[np.float64]
    along_m: float  # the meeting point's distance along its route
    route_xy: NDArray[np.float64]
    velocity: NDArray[np.float64]  # (3,)
    altitude_m: float
    lead_s: float


class FlightFollower:
    """``step(t, own_pos, own_vel, airborne)`` -> the sensor's track reports for this update."""

    def __init__(self, islands: Islands, scenario: Scenario, configuration: str, seed: int = 0) -> None:
        self.geo = geo = islands.geography
        self.rng = np.random.default_rng(seed)
        fixed = iter(intruder_specs(islands, scenario, configuration, scenario.departure_s))
        codes = {name: c.code for name, c in islands.intruders.classes.items()}
        caution_m = islands.configurations[configuration].envelope.caution_m
        specs: list[IntruderSpec] = []
        self.pending: list[PendingEncounter] = []
        for e in scenario.intruders:
            spec = next(fixed)  # one per intruder, in order: used as is unless it is an encounter
            p = e.placement
            if not isinstance(p, Encounter):
                specs.append(spec)
                continue
            loc = geo.locations[p.location]
            route_xy = geo.routes[loc.route].xy_m
            lat, lon, course = geo.location_point(p.location)
            lx, ly, _ = geo.frame.to_local(lat, lon, 0.0)
            right = np.array([math.cos(course), -math.sin(course)])
            meet = np.array([float(lx), float(ly)]) + right * p.miss_for(caution_m)
            icourse = course + DIRECTION_OFFSET_RAD[p.direction]
            vel = np.array([math.sin(icourse), math.cos(icourse), 0.0]) * p.speed_m_s
            along = along_track_m(np.array([float(lx), float(ly)]), route_xy)
            self.pending.append(PendingEncounter(len(specs), meet, along, route_xy, vel, p.altitude_m, p.lead_s))
            hidden = (0.0, 0.0, 0.0)  # appears at math.inf until placed
            behaviour = BEHAVIOURS[e.behaviour]
            specs.append(IntruderSpec(e.track_id, codes[e.class_name], behaviour, math.inf, hidden, hidden))
        self.intruders = IntruderSet(specs, islands.intruders, caution_m, rng=self.rng)
        self.sensor = DetectionSensor(scenario.sensor, self.rng)
        self._sense_period_s = 1.0 / scenario.sensor.rate_hz
        self._last_t: float | None = None
        self._last_sweep = -math.inf
        self.placed: list[dict[str, float]] = []  # when and where each encounter intruder appeared

    def _place(self, t_s: float, own_pos: NDArray[np.float64], own_vel: NDArray[np.float64], airborne: bool) -> None:
        speed = math.hypot(own_vel[0], own_vel[1])
        if not self.pending or not airborne or speed < MIN_SPEED_M_S:
            return
        for p in list(self.pending):
            to_go_m = p.along_m - along_track_m(own_pos[:2], p.route_xy)
            if to_go_m <= 0:
                continue  # past it (or on another route): not this flight's encounter yet
            eta_s = to_go_m / speed
            if eta_s > p.lead_s:
                continue
            start = np.array([*p.meet_xy, p.altitude_m]) - p.velocity * eta_s
            s = self.intruders
            s.place(p.index, t_s, start, p.velocity)
            self.pending.remove(p)
            self.placed.append({"track": int(s.track_id[p.index]), "t_s": t_s, "eta_s": eta_s,
                                "meet_t_s": t_s + eta_s})  # fmt: skip

    def step(
        self, t_s: float, own_pos: NDArray[np.float64], own_vel: NDArray[np.float64], airborne: bool
    ) -> TrackBatch:
        if self._last_t is not None and t_s <= self._last_t:
            return TrackBatch.empty()  # the same or an older own state: nothing moves
        if self._last_t is not None:
            self.intruders.step(self._last_t, t_s - self._last_t, own_pos, own_vel)
        self._last_t = t_s
        self._place(t_s, own_pos, own_vel, airborne)
        if t_s - self._last_sweep + 1e-9 < self._sense_period_s:
            return TrackBatch.empty()
        self._last_sweep = t_s
        return self.sensor.sweep(t_s, self.intruders, own_pos)

    def passed(self, own_pos: NDArray[np.float64], own_vel: NDArray[np.float64], range_m: float = PASSED_M) -> bool:
        """Every intruder has appeared, is farther than ``range_m`` and opening: the encounters are over."""
        s = self.intruders
        t = self._last_t if self._last_t is not None else -math.inf
        if self.pending or not len(s.track_id) or not (s.appear_s <= t).all():
            return False
        rel = s.pos - own_pos
        opening = np.einsum("ij,ij->i", rel, s.vel - own_vel) > 0
        return bool(((np.linalg.norm(rel, axis=1) > range_m) & opening).all())

    def truth(self) -> list[tuple[float, float, float]]:
        """Intruder positions now; one that has not appeared yet is NaN (no CPA against it)."""
        s = self.intruders
        t = self._last_t if self._last_t is not None else -math.inf
        return [tuple(float(v) for v in s.pos[i]) if s.appear_s[i] <= t else (math.nan,) * 3
                for i in range(len(s.track_id))]  # fmt: skip
