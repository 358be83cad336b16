"""The ground phase (SPEC section 2): the take-off delay check at V1, as a stepped state machine.

The check runs at the scheduled departure and is repeated at the hold times: route 1 at +0 and
+hold; route 2 at +hold+replan and +2 hold+replan; then the flight is postponed. A route is
clear when no intruder is overhead (within the overhead radius of V1, below its ceiling,
whatever its heading) and none is inside or heading into that route's departure corridor (a
tube around the route's first kilometres, see ``geography.toml``) within the look-ahead time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uamcas_mav.core.inputs import TrackBatch
from uamcas_mav.core.outputs import DepartOnRoute, HoldOnGround, Manoeuvre, Postpone
from uamcas_mav.core.tracks import TrackTable
from uamcas_mav.errors import EngineInputError, TimeWentBackwards
from uamcas_mav.geo.polyline import distance_to_polyline
from uamcas_mav.islands import Islands

_LOOKAHEAD_SAMPLES = 61


@dataclass(frozen=True)
class Assessment:
    """Which tracks make a departure unsafe at one check."""

    t_s: float
    overhead: tuple[int, ...]
    into_corridor: dict[str, tuple[int, ...]]

    def route_clear(self, route: str) -> bool:
        return not self.overhead and not self.into_corridor.get(route)


@dataclass(frozen=True)
class GroundDecision:
    t_s: float
    check: int  # 0..3: which of the four checks made it
    decision: Manoeuvre  # HoldOnGround, DepartOnRoute or Postpone
    assessment: Assessment

    @property
    def ground_delay_s(self) -> float | None:
        """D_G, or None when the flight is postponed (infinite delay)."""
        if isinstance(self.decision, DepartOnRoute):
            return self.decision.ground_delay_s
        return None


class DepartureCheck:
    def __init__(self, islands: Islands, scheduled_s: float, routes: tuple[str, str] = ("route1", "route2")) -> None:
        if not math.isfinite(scheduled_s):
            raise EngineInputError(f"scheduled departure must be finite, got {scheduled_s}")
        geo = islands.geography
        for r in routes:
            if r not in geo.routes:
                raise EngineInputError(f"unknown route {r!r} (one of {', '.join(geo.routes)})")
        g = islands.manoeuvres.ground
        self._zone = geo.departure
        self._routes = routes
        self._origin_xy = geo.routes[routes[0]].xy_m[0]
        self._corridor = {r: geo.routes[r].head_xy_m(self._zone.corridor_length_m) for r in routes}
        self._scheduled = scheduled_s
        # (time of the check, route checked) for checks 0..3.
        self._checks = (
            (scheduled_s, routes[0]),
            (scheduled_s + g.hold_s, routes[0]),
            (scheduled_s + g.hold_s + g.replan_s, routes[1]),
            (scheduled_s + 2 * g.hold_s + g.replan_s, routes[1]),
        )
        self._next = 0
        self._tracks = TrackTable(islands.intruders)
        self._last_t = -math.inf
        self.decisions: list[GroundDecision] = []

    @property
    def tracks(self) -> TrackTable:
        return self._tracks

    @property
    def done(self) -> bool:
        return self._next >= len(self._checks) or (
            bool(self.decisions) and not isinstance(self.decisions[-1].decision, HoldOnGround)
        )

    @property
    def next_check_s(self) -> float | None:
        return None if self.done else self._checks[self._next][0]

    def step(self, now_s: float, tracks: TrackBatch | None = None) -> GroundDecision | None:
        """Feed tracks; at a check time, decide. Returns the decision made at this step, if any."""
        if now_s < self._last_t:
            raise TimeWentBackwards(f"step at {now_s} s after a step at {self._last_t} s")
        self._last_t = now_s
        if tracks is not None:
            self._tracks.ingest(tracks, now_s)
        self._tracks.expire(now_s)
        if self.done or now_s < self._checks[self._next][0]:
            return None
        check = self._next
        t_check, route = self._checks[check]
        a = self.assess(now_s)
        self._next += 1
        if a.route_clear(route):
            decision: Manoeuvre = DepartOnRoute(
                now_s, None, f"check {check}: {route} clear", route, t_check - self._scheduled
            )
        elif check + 1 < len(self._checks):
            why = "overhead" if a.overhead else f"heading into {route}"
            decision = HoldOnGround(
                now_s,
                a.overhead[0] if a.overhead else a.into_corridor[route][0],
                f"check {check}: intruder {why}",
                self._checks[check + 1][0],
            )
        else:
            decision = Postpone(now_s, None, "intruder activity has not cleared")
        result = GroundDecision(now_s, check, decision, a)
        self.decisions.append(result)
        return result

    def assess(self, now_s: float) -> Assessment:
        T = self._tracks
        z = self._zone
        pos = T.pos + T.vel * (now_s - T.t_obs)[:, None]
        rel = pos[:, :2] - self._origin_xy
        dist = np.hypot(rel[:, 0], rel[:, 1])
        scanned = dist <= z.scan_radius_m
        overhead = scanned & (dist <= z.overhead_radius_m) & (pos[:, 2] <= z.overhead_ceiling_m)
        # Straight-line futures, sampled over the look-ahead: (tracks, samples, 2).
        t = np.linspace(0.0, z.lookahead_s, _LOOKAHEAD_SAMPLES)
        future = pos[:, None, :2] + T.vel[:, None, :2] * t[None, :, None]
        into = {}
        for r in self._routes:  # two routes: a loop over routes, not over tracks
            inside = distance_to_polyline(future, self._corridor[r]) <= z.corridor_half_width_m
            into[r] = tuple(int(i) for i in T.track_id[scanned & inside.any(axis=1)])
        return Assessment(now_s, tuple(int(i) for i in T.track_id[overhead]), into)
