"""The take-off delay check (SPEC section 2): all five outcomes, at the sim times of the checks."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from uamcas_mav.core.ground import DepartureCheck, GroundDecision
from uamcas_mav.core.inputs import TrackBatch
from uamcas_mav.core.outputs import DepartOnRoute, HoldOnGround, Postpone
from uamcas_mav.geo.frame import geodesic_point
from uamcas_mav.geo.polyline import distance_to_polyline

T0 = 1000.0  # scheduled departure


@dataclass
class Drone:
    track_id: int
    xy: tuple[float, float]
    velocity: tuple[float, float] = (0.0, 0.0)
    until_s: float = math.inf  # no more sensor updates after this time
    z_m: float = 100.0

    def at(self, t: float) -> tuple[float, float]:
        return self.xy[0] + self.velocity[0] * (t - T0), self.xy[1] + self.velocity[1] * (t - T0)


def fly_checks(islands, drones: list[Drone]) -> list[GroundDecision]:
    check = DepartureCheck(islands, T0)
    t = 0.0
    while not check.done:
        live = [d for d in drones if t <= d.until_s]
        xy = [d.at(t) for d in live]
        batch = TrackBatch.of(
            [d.track_id for d in live],
            t,
            [p[0] for p in xy],
            [p[1] for p in xy],
            [d.z_m for d in live],
            [math.hypot(*d.velocity) for d in live],
            [math.atan2(*d.velocity) % (2 * math.pi) for d in live],
            0.0,
            1,
        )
        check.step(t, batch)
        t += 1.0
    return check.decisions


def local(islands, lat: float, lon: float) -> tuple[float, float]:
    x, y, _ = islands.geography.frame.to_local(lat, lon, 0.0)
    return float(x), float(y)


@pytest.fixture
def points(islands):
    """A point in route 1's corridor only (Dietersheim) and one in route 2's only (10 km towards V3)."""
    geo = islands.geography
    r2 = geo.routes["route2"]
    lat, lon = geodesic_point(r2.lat_deg[0], r2.lon_deg[0], r2.first_leg_bearing_rad, 10_000.0)
    p1 = local(islands, 48.27917, 11.69833)
    p2 = local(islands, lat, lon)
    corridors = {r: geo.routes[r].head_xy_m(geo.departure.corridor_length_m) for r in ("route1", "route2")}
    half = geo.departure.corridor_half_width_m
    assert (
        distance_to_polyline(np.array(p1), corridors["route1"])
        < half
        < distance_to_polyline(np.array(p1), corridors["route2"])
    )
    assert (
        distance_to_polyline(np.array(p2), corridors["route2"])
        < half
        < distance_to_polyline(np.array(p2), corridors["route1"])
    )
    return p1, p2


def summary(decisions: list[GroundDecision]) -> list[tuple[float, str, str | None]]:
    out = []
    for d in decisions:
        m = d.decision
        route = m.route if isinstance(m, DepartOnRoute) else None
        out.append((d.t_s, type(m).__name__, route))
    return out


def test_depart_on_schedule_route1(islands) -> None:
    # Far away and flying away from both corridors: not a reason to wait.
    decisions = fly_checks(islands, [Drone(1, (6000.0, 3000.0), (10.0, 5.0))])
    assert summary(decisions) == [(T0, "DepartOnRoute", "route1")]
    assert decisions[-1].ground_delay_s == 0.0


@pytest.mark.parametrize("velocity", [(0.0, 0.0), (3.0, 3.0)], ids=["hovering", "leaving"])
def test_overhead_holds_five_minutes_then_route1(islands, velocity) -> None:
    # Overhead (within 500 m of V1) is dangerous whatever its heading; it is gone by the re-check.
    decisions = fly_checks(islands, [Drone(1, (200.0, -100.0), velocity, until_s=T0 + 100.0)])
    assert summary(decisions) == [(T0, "HoldOnGround", None), (T0 + 300, "DepartOnRoute", "route1")]
    assert decisions[0].assessment.overhead == (1,)
    assert isinstance(decisions[0].decision, HoldOnGround) and decisions[0].decision.until_s == T0 + 300
    assert decisions[-1].ground_delay_s == 300.0


def test_route1_blocked_switch_to_route2_at_six_minutes(islands, points) -> None:
    p1, _ = points
    decisions = fly_checks(islands, [Drone(1, p1)])
    assert summary(decisions) == [
        (T0, "HoldOnGround", None),
        (T0 + 300, "HoldOnGround", None),
        (T0 + 360, "DepartOnRoute", "route2"),
    ]
    assert decisions[-1].ground_delay_s == 360.0


def test_both_routes_then_route2_at_eleven_minutes(islands, points) -> None:
    p1, p2 = points
    decisions = fly_checks(islands, [Drone(1, p1), Drone(2, p2, until_s=T0 + 500.0)])
    assert summary(decisions) == [
        (T0, "HoldOnGround", None),
        (T0 + 300, "HoldOnGround", None),
        (T0 + 360, "HoldOnGround", None),
        (T0 + 660, "DepartOnRoute", "route2"),
    ]
    assert decisions[2].assessment.into_corridor["route2"] == (2,)
    assert decisions[-1].ground_delay_s == 660.0


def test_postponed_when_activity_does_not_clear(islands, points) -> None:
    p1, p2 = points
    decisions = fly_checks(islands, [Drone(1, p1), Drone(2, p2)])
    assert [s[1] for s in summary(decisions)] == ["HoldOnGround"] * 3 + ["Postpone"]
    assert decisions[-1].t_s == T0 + 660
    assert isinstance(decisions[-1].decision, Postpone)
    assert decisions[-1].ground_delay_s is None


def test_heading_into_a_corridor_counts_before_it_gets_there(islands, points) -> None:
    p1, _ = points
    # 3 km east of Dietersheim, flying west at 15 m/s: in route 1's corridor within 200 s.
    approaching = Drone(1, (p1[0] + 3000.0, p1[1]), (-15.0, 0.0))
    decisions = fly_checks(islands, [approaching])
    a = decisions[0].assessment
    assert a.into_corridor["route1"] == (1,)
    # The same drone flying north, parallel to route 1's corridor and outside it, is no reason to wait.
    parallel = Drone(1, (p1[0] + 3000.0, p1[1]), (0.0, 15.0))
    assert summary(fly_checks(islands, [parallel])) == [(T0, "DepartOnRoute", "route1")]
