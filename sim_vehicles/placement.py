"""Placing a scenario's vehicles: the ownship on its route, intruders from the scenario file.

An *encounter* intruder meets the ownship at a conflict location at the time the ownship's
reference flight (same configuration, no intruders, departing on schedule) passes it.
"""

from __future__ import annotations

import math

import numpy as np

from sim_vehicles.intruders import BEHAVIOURS, TRAJECTORY, IntruderSpec
from sim_vehicles.ownship import Ownship
from sim_vehicles.trajectory import load_trajectory
from uamcas_mav.islands import Islands
from uamcas_mav.scenario import CsvPlacement, Encounter, Scenario

DIRECTION_OFFSET_RAD = {"head-on": math.pi, "right": -math.pi / 2, "left": math.pi / 2, "same-direction": 0.0}


def build_ownship(islands: Islands, route: str, configuration: str) -> Ownship:
    geo = islands.geography
    r = geo.routes[route]
    dest = geo.vertiports[r.via[-1]]
    return Ownship(
        islands.configurations[configuration],
        r.xy_m,
        geo.cruise_altitude_m,
        0.0,
        dest.elevation_amsl_m - geo.frame.origin_alt_amsl_m,
    )


def reference_track(islands: Islands, route: str, configuration: str, dt_s: float = 0.1) -> tuple[float, np.ndarray]:
    """Fly the route with no intruders: (flight time take-off to touch-down, samples t, x, y)."""
    own = build_ownship(islands, route, configuration)
    own.depart(0.0)
    samples = []
    while not own.landed and own.s.t_s < 20_000:
        k = own.steady_steps(dt_s)
        if k >= 10:  # steady climb, cruise or descent: many steps at once, every step still sampled
            s = own.s
            t, x0, y0 = s.t_s, s.x_m, s.y_m
            dx, dy = s.speed_m_s * math.sin(s.course_rad) * dt_s, s.speed_m_s * math.cos(s.course_rad) * dt_s
            for i in range(1, k + 1):
                t += dt_s
                samples.append((t, x0 + dx * i, y0 + dy * i))
            own.coast(k, dt_s)
            continue
        own.step(dt_s)
        samples.append((own.s.t_s, own.s.x_m, own.s.y_m))
    assert own.touchdown_s is not None, "reference flight did not land"
    return own.touchdown_s, np.array(samples)


#: reference flights already flown, by (route, configuration, dt): a caller that flies many scenarios
#: with the same islands passes one dict to every call (a campaign worker does)
References = dict[tuple[str, str, float], tuple[float, np.ndarray]]


def cached_reference(
    islands: Islands, route: str, configuration: str, dt_s: float, cache: References | None
) -> tuple[float, np.ndarray]:
    key = (route, configuration, dt_s)
    if cache is None:
        return reference_track(islands, route, configuration, dt_s)
    if key not in cache:
        cache[key] = reference_track(islands, route, configuration, dt_s)
    return cache[key]


def intruder_specs(
    islands: Islands,
    scenario: Scenario,
    configuration: str,
    departure_s: float,
    references: References | None = None,
) -> list[IntruderSpec]:
    geo = islands.geography
    codes = {name: c.code for name, c in islands.intruders.classes.items()}
    caution_m = islands.configurations[configuration].envelope.caution_m
    specs = []
    for e in scenario.intruders:
        p = e.placement
        if isinstance(p, Encounter):
            loc = geo.locations[p.location]
            samples = cached_reference(islands, loc.route, configuration, 0.1, references)[1]
            lat, lon, course = geo.location_point(p.location)
            lx, ly, _ = geo.frame.to_local(lat, lon, 0.0)
            k = int(np.argmin(np.hypot(samples[:, 1] - lx, samples[:, 2] - ly)))
            meet_s = departure_s + float(samples[k, 0])
            icourse = course + DIRECTION_OFFSET_RAD[p.direction]
            right = np.array([math.cos(course), -math.sin(course)])
            meet = np.array([float(lx), float(ly)]) + right * p.miss_for(caution_m)
            vel = np.array([math.sin(icourse), math.cos(icourse)]) * p.speed_m_s
            start = meet - vel * p.lead_s
            specs.append(
                IntruderSpec(
                    e.track_id,
                    codes[e.class_name],
                    BEHAVIOURS[e.behaviour],
                    meet_s - p.lead_s,
                    (float(start[0]), float(start[1]), p.altitude_m),
                    (float(vel[0]), float(vel[1]), 0.0),
                )
            )
        elif isinstance(p, CsvPlacement):
            traj = load_trajectory(p.path, geo.frame, p.time_offset_s)
            specs.append(
                IntruderSpec(
                    e.track_id,
                    codes[e.class_name],
                    TRAJECTORY,
                    float(traj.t_s[0]),
                    tuple(float(v) for v in traj.xyz_m[0]),  # type: ignore[arg-type]
                    tuple(float(v) for v in traj.vel_m_s[0]),  # type: ignore[arg-type]
                    trajectory=traj,
                )
            )
        else:
            x, y, _ = geo.frame.to_local(p.lat_deg, p.lon_deg, 0.0)
            c = math.radians(p.course_deg)
            specs.append(
                IntruderSpec(
                    e.track_id,
                    codes[e.class_name],
                    BEHAVIOURS[e.behaviour],
                    p.appear_s,
                    (float(x), float(y), p.altitude_m),
                    (p.speed_m_s * math.sin(c), p.speed_m_s * math.cos(c), p.climb_m_s),
                )
            )
    return specs
