"""The local frame of the mission area, and geodesic distance and bearing, all through pyproj.

Frame: x east, y north (metres, an azimuthal equidistant projection centred on the origin
vertiport), z up = altitude above the origin's elevation. Why not a topocentric (ECEF-tangent)
frame: 29 km from its origin the tangent plane is 66 m above the ground, so "vertical separation"
of two nearby aircraft there would pick up the tilt of the plane. Here z is exactly the altitude
difference, and horizontal distances are within a few ppm of geodesic over a 30 km area.
Courses are radians clockwise from true north.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pyproj import Geod, Transformer

_GEOD = Geod(ellps="WGS84")


@dataclass(frozen=True)
class Frame:
    """A local tangent frame; ``origin_alt_amsl_m`` is where z = 0."""

    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_amsl_m: float
    _fwd: Transformer = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        crs = (
            f"+proj=aeqd +lat_0={self.origin_lat_deg} +lon_0={self.origin_lon_deg} "
            "+x_0=0 +y_0=0 +ellps=WGS84 +units=m +no_defs"
        )
        object.__setattr__(self, "_fwd", Transformer.from_crs("EPSG:4326", crs, always_xy=True))

    def to_local(
        self, lat_deg: ArrayLike, lon_deg: ArrayLike, alt_amsl_m: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        x, y = self._fwd.transform(np.asarray(lon_deg, float), np.asarray(lat_deg, float))
        return np.asarray(x, float), np.asarray(y, float), np.asarray(alt_amsl_m, float) - self.origin_alt_amsl_m

    def to_geodetic(
        self, x_m: ArrayLike, y_m: ArrayLike, z_m: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Inverse of :meth:`to_local`: (lat_deg, lon_deg, alt_amsl_m)."""
        lon, lat = self._fwd.transform(np.asarray(x_m, float), np.asarray(y_m, float), direction="INVERSE")
        return np.asarray(lat, float), np.asarray(lon, float), np.asarray(z_m, float) + self.origin_alt_amsl_m

    def point_to_local(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> tuple[float, float, float]:
        """:meth:`to_local` of one point in plain floats: a fifth of the cost, for what runs every step."""
        x, y = self._fwd.transform(float(lon_deg), float(lat_deg))
        return float(x), float(y), float(alt_amsl_m) - self.origin_alt_amsl_m

    def point_to_geodetic(self, x_m: float, y_m: float, z_m: float) -> tuple[float, float, float]:
        """:meth:`to_geodetic` of one point in plain floats."""
        lon, lat = self._fwd.transform(float(x_m), float(y_m), direction="INVERSE")
        return float(lat), float(lon), float(z_m) + self.origin_alt_amsl_m


def _inv(lat1: ArrayLike, lon1: ArrayLike, lat2: ArrayLike, lon2: ArrayLike) -> tuple[NDArray, NDArray]:
    """Geod.inv with numpy broadcasting; returns (azimuth_deg, distance_m) in the broadcast shape."""
    la1, lo1, la2, lo2 = np.broadcast_arrays(*(np.asarray(a, float) for a in (lat1, lon1, lat2, lon2)))
    flat = [np.ascontiguousarray(a).ravel() for a in (lo1, la1, lo2, la2)]
    az, _, dist = _GEOD.inv(*flat)
    return np.asarray(az, float).reshape(la1.shape), np.asarray(dist, float).reshape(la1.shape)


def geodesic_distance_m(lat1: ArrayLike, lon1: ArrayLike, lat2: ArrayLike, lon2: ArrayLike) -> NDArray[np.float64]:
    return _inv(lat1, lon1, lat2, lon2)[1]


def geodesic_bearing_rad(lat1: ArrayLike, lon1: ArrayLike, lat2: ArrayLike, lon2: ArrayLike) -> NDArray[np.float64]:
    """Initial bearing from point 1 to point 2, radians clockwise from north in [0, 2 pi)."""
    return np.mod(np.radians(_inv(lat1, lon1, lat2, lon2)[0]), 2 * np.pi)


def geodesic_bearing_point(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """:func:`geodesic_bearing_rad` of one pair of points in plain floats."""
    az, _, _ = _GEOD.inv(float(lon1), float(lat1), float(lon2), float(lat2))
    return math.radians(az) % (2 * math.pi)


def geodesic_point(lat_deg: float, lon_deg: float, bearing_rad: float, distance_m: float) -> tuple[float, float]:
    """The point reached from (lat, lon) along a geodesic: (lat_deg, lon_deg)."""
    lon, lat, _ = _GEOD.fwd(float(lon_deg), float(lat_deg), math.degrees(bearing_rad), float(distance_m))
    return float(lat), float(lon)


def wrap_pi(angle_rad: ArrayLike) -> NDArray[np.float64]:
    """Wrap to (-pi, pi]."""
    a = np.asarray(angle_rad, float)
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def course_of(ve_m_s: ArrayLike, vn_m_s: ArrayLike) -> NDArray[np.float64]:
    """Course over ground in [0, 2 pi), clockwise from north, from east and north velocity."""
    return np.mod(np.arctan2(np.asarray(ve_m_s, float), np.asarray(vn_m_s, float)), 2 * np.pi)
