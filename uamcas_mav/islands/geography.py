"""Island 1: vertiports, routes, conflict locations and the departure zone, as frozen objects."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from uamcas_mav.geo.frame import Frame, geodesic_bearing_rad, geodesic_distance_m, geodesic_point
from uamcas_mav.islands.reader import Table, load_toml


@dataclass(frozen=True)
class Vertiport:
    key: str  # "V1"
    name: str  # "EDDM"
    role: str
    lat_deg: float
    lon_deg: float
    elevation_amsl_m: float


@dataclass(frozen=True)
class Route:
    """A route as named points; ``xy_m`` is the polyline in the mission frame."""

    name: str
    description: str
    via: tuple[str, ...]
    lat_deg: tuple[float, ...]
    lon_deg: tuple[float, ...]
    leg_length_m: tuple[float, ...]
    xy_m: NDArray[np.float64]

    @property
    def length_m(self) -> float:
        return float(sum(self.leg_length_m))

    @property
    def first_leg_bearing_rad(self) -> float:
        return float(geodesic_bearing_rad(self.lat_deg[0], self.lon_deg[0], self.lat_deg[1], self.lon_deg[1]))

    def head_xy_m(self, length_m: float) -> NDArray[np.float64]:
        """The first ``length_m`` of the route as a polyline in the mission frame."""
        seg = np.diff(self.xy_m, axis=0)
        cum = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])
        if length_m >= cum[-1]:
            return self.xy_m.copy()
        k = int(np.searchsorted(cum, length_m))  # the segment that holds the cut
        frac = (length_m - cum[k - 1]) / (cum[k] - cum[k - 1])
        cut = self.xy_m[k - 1] + frac * seg[k - 1]
        return np.vstack([self.xy_m[:k], cut])

    def point_at(self, fraction: float) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, course_rad) at a fraction of the route length, along the geodesic legs."""
        remaining = fraction * self.length_m
        for i, leg in enumerate(self.leg_length_m):
            if remaining <= leg or i == len(self.leg_length_m) - 1:
                course = float(
                    geodesic_bearing_rad(self.lat_deg[i], self.lon_deg[i], self.lat_deg[i + 1], self.lon_deg[i + 1])
                )
                lat, lon = geodesic_point(self.lat_deg[i], self.lon_deg[i], course, min(remaining, leg))
                return lat, lon, course
            remaining -= leg
        raise AssertionError("unreachable")


@dataclass(frozen=True)
class Location:
    key: str  # "L1"
    route: str
    fraction: float


@dataclass(frozen=True)
class DepartureZone:
    overhead_radius_m: float
    overhead_ceiling_m: float
    corridor_half_width_m: float
    corridor_length_m: float
    scan_radius_m: float
    lookahead_s: float


@dataclass(frozen=True)
class Geography:
    frame: Frame
    vertiports: dict[str, Vertiport]
    routes: dict[str, Route]
    locations: dict[str, Location]
    cruise_altitude_m: float
    departure: DepartureZone
    vertiport_xy_m: NDArray[np.float64]  # (n, 2), in the order of ``vertiports``

    def location_point(self, key: str) -> tuple[float, float, float]:
        loc = self.locations[key]
        return self.routes[loc.route].point_at(loc.fraction)

    def nearest_vertiport(self, x_m: float, y_m: float) -> Vertiport:
        """Nearest by geodesic distance from a point of the mission frame (SPEC 3.4)."""
        lat, lon, _ = self.frame.to_geodetic(x_m, y_m, 0.0)
        ports = list(self.vertiports.values())
        dist = geodesic_distance_m(lat, lon, [p.lat_deg for p in ports], [p.lon_deg for p in ports])
        return ports[int(np.argmin(dist))]


def load_geography(path: Path) -> Geography:
    root = Table(load_toml(path), str(path))
    vertiports: dict[str, Vertiport] = {}
    for key, t in root.tables("vertiports"):
        lat, lon = t.float_pair("position")
        _check_latlon(t, "position", lat, lon)
        vertiports[key] = Vertiport(
            key, t.str("name"), t.str("role"), lat, lon, t.float("elevation_amsl_m", min=-500.0, max=9000.0)
        )
        t.done()
    if not vertiports:
        raise root.error("vertiports", "at least one vertiport is needed")

    frame_t = root.table("frame")
    origin_key = frame_t.str("origin", choices=tuple(vertiports))
    frame_t.done()
    origin = vertiports[origin_key]
    frame = Frame(origin.lat_deg, origin.lon_deg, origin.elevation_amsl_m)

    named: dict[str, tuple[float, float]] = {k: (v.lat_deg, v.lon_deg) for k, v in vertiports.items()}
    wp_t = root.table("waypoints", required=False)
    for key in wp_t.names():
        lat, lon = wp_t.float_pair(key)
        _check_latlon(wp_t, key, lat, lon)
        named[key] = (lat, lon)
    wp_t.done()

    routes: dict[str, Route] = {}
    for name, t in root.tables("routes"):
        via = t.str_list("via")
        if len(via) < 2:
            raise t.error("via", "a route needs at least two points")
        for point in via:
            if point not in named:
                raise t.error("via", f"unknown point {point!r} (not a vertiport or waypoint)")
        lats = tuple(named[p][0] for p in via)
        lons = tuple(named[p][1] for p in via)
        legs = tuple(float(d) for d in geodesic_distance_m(lats[:-1], lons[:-1], lats[1:], lons[1:]))
        x, y, _ = frame.to_local(lats, lons, 0.0)
        routes[name] = Route(
            name, t.str("description", default=""), tuple(via), lats, lons, legs, np.column_stack([x, y])
        )
        t.done()

    cruise = root.table("cruise")
    cruise_alt = cruise.float("altitude_m", min=0.0, exclusive_min=True, max=3000.0)
    cruise.done()

    locations: dict[str, Location] = {}
    for key, t in root.tables("locations"):
        route = t.str("route", choices=tuple(routes))
        locations[key] = Location(key, route, t.float("fraction", min=0.0, max=1.0))
        t.done()

    d = root.table("departure")
    departure = DepartureZone(
        overhead_radius_m=d.float("overhead_radius_m", min=0.0, exclusive_min=True),
        overhead_ceiling_m=d.float("overhead_ceiling_m", min=0.0, exclusive_min=True),
        corridor_half_width_m=d.float("corridor_half_width_m", min=0.0, exclusive_min=True),
        corridor_length_m=d.float("corridor_length_m", min=0.0, exclusive_min=True),
        scan_radius_m=d.float("scan_radius_m", min=0.0, exclusive_min=True),
        lookahead_s=d.float("lookahead_s", min=0.0),
    )
    d.done()
    root.done()
    vx, vy, _ = frame.to_local([v.lat_deg for v in vertiports.values()], [v.lon_deg for v in vertiports.values()], 0.0)
    return Geography(frame, vertiports, routes, locations, cruise_alt, departure, np.column_stack([vx, vy]))


def _check_latlon(t: Table, key: str, lat: float, lon: float) -> None:
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise t.error(key, f"out of range: ({lat}, {lon}) is not a latitude/longitude in degrees")
