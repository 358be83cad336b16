"""Geometry: the mission frame, route facts of SPEC Island 1, and the CPA kernel (properties)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uamcas_mav.geo.cpa import cpa, cpa_scalar
from uamcas_mav.geo.frame import geodesic_distance_m

coord = st.floats(-20_000, 20_000, allow_nan=False)
speed = st.floats(-100, 100, allow_nan=False)
vec = st.tuples(coord, coord, st.floats(-500, 500, allow_nan=False))
vel = st.tuples(speed, speed, st.floats(-20, 20, allow_nan=False))


def test_frame_round_trip_and_distances(islands) -> None:
    f = islands.geography.frame
    lat = np.array([48.35398, 48.14083, 48.23889])
    lon = np.array([11.78156, 11.55500, 11.55917])
    alt = np.array([448.0, 519.0, 486.0])
    x, y, z = f.to_local(lat, lon, alt)
    assert x[0] == pytest.approx(0.0, abs=1e-6) and y[0] == pytest.approx(0.0, abs=1e-6)
    assert z.tolist() == pytest.approx([0.0, 71.0, 38.0])  # z is exactly altitude above V1
    la, lo, al = f.to_geodetic(x, y, z)
    assert la == pytest.approx(lat, abs=1e-9) and lo == pytest.approx(lon, abs=1e-9)
    assert al == pytest.approx(alt)
    # Horizontal distance in the frame agrees with the geodesic to a few ppm over the area.
    planar = math.hypot(x[1] - x[2], y[1] - y[2])
    geodesic = float(geodesic_distance_m(lat[1], lon[1], lat[2], lon[2]))
    assert planar == pytest.approx(geodesic, rel=2e-5)


def test_route_lengths_and_conflict_locations(islands) -> None:
    geo = islands.geography
    assert geo.routes["route1"].length_m == pytest.approx(32_300, abs=200)  # SPEC: about 32 km along the Isar
    assert geo.routes["route2"].length_m == pytest.approx(31_700, abs=200)  # about 31.7 km via EDNX
    nearest = {}
    for key in ("L1", "L2", "L3", "L4"):
        lat, lon, _ = geo.location_point(key)
        x, y, _ = geo.frame.to_local(lat, lon, 0.0)
        nearest[key] = geo.nearest_vertiport(float(x), float(y)).key
    # The table's diversion destinations follow from the geometry (SPEC 3.4).
    assert nearest == {"L1": "V3", "L2": "V2", "L3": "V2", "L4": "V3"}


@pytest.mark.parametrize(("route", "start", "end"), [("route1", 0.38, 0.72), ("route2", 0.33, 0.83)])
def test_v3_nearest_along_the_route(islands, route, start, end) -> None:
    geo = islands.geography
    fractions = np.linspace(0.0, 1.0, 201)
    v3 = []
    for f in fractions:
        lat, lon, _ = geo.routes[route].point_at(float(f))
        x, y, _ = geo.frame.to_local(lat, lon, 0.0)
        v3.append(geo.nearest_vertiport(float(x), float(y)).key == "V3")
    where = fractions[np.array(v3)]
    assert where.min() == pytest.approx(start, abs=0.02) and where.max() == pytest.approx(end, abs=0.02)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(vec, vel), min_size=1, max_size=20), st.one_of(st.just(math.inf), st.floats(0, 600)))
def test_vectorised_cpa_agrees_with_scalar_reference(pairs, horizon) -> None:
    rel = np.array([p for p, _ in pairs], float)
    relv = np.array([v for _, v in pairs], float)
    got = cpa(rel, relv, horizon)
    for i, (p, v) in enumerate(pairs):
        ref = cpa_scalar(p, v, horizon)
        assert got.t_s[i] == pytest.approx(ref.t_s, rel=1e-9, abs=1e-9)
        assert got.distance_m[i] == pytest.approx(ref.distance_m, rel=1e-9, abs=1e-6)
        assert got.horizontal_m[i] == pytest.approx(ref.horizontal_m, rel=1e-9, abs=1e-6)
        assert got.vertical_m[i] == pytest.approx(ref.vertical_m, rel=1e-9, abs=1e-6)


@settings(max_examples=300, deadline=None)
@given(vec, vel, vec, vel, vec)
def test_cpa_symmetric_and_translation_invariant(p_own, v_own, p_int, v_int, shift) -> None:
    def pair(a, va, b, vb):
        return cpa_scalar(tuple(np.subtract(b, a)), tuple(np.subtract(vb, va)))

    base = pair(p_own, v_own, p_int, v_int)
    swapped = pair(p_int, v_int, p_own, v_own)
    moved = pair(tuple(np.add(p_own, shift)), v_own, tuple(np.add(p_int, shift)), v_int)
    for other in (swapped, moved):
        assert other.t_s == pytest.approx(base.t_s, rel=1e-6, abs=1e-6)
        assert other.distance_m == pytest.approx(base.distance_m, rel=1e-6, abs=1e-4)


@settings(max_examples=300, deadline=None)
@given(vec, vel)
def test_cpa_is_the_minimum_over_time(p, v) -> None:
    c = cpa_scalar(p, v)
    ts = np.linspace(0.0, max(2 * c.t_s, 100.0), 200)
    dist = np.linalg.norm(np.array(p)[None, :] + np.array(v)[None, :] * ts[:, None], axis=1)
    # Below 1e-6 m/s the relative velocity counts as zero (CPA now): allow that drift over the window.
    assert c.distance_m <= dist.min() + 1e-6 + 1e-6 * ts.max()
    assert c.distance_m <= math.dist(p, (0, 0, 0)) + 1e-9
    assert c.distance_m == pytest.approx(math.hypot(c.horizontal_m, c.vertical_m))


def test_zero_relative_velocity_means_cpa_now() -> None:
    c = cpa(np.array([[300.0, 400.0, 12.0]]), np.zeros((1, 3)))
    assert c.t_s[0] == 0.0
    assert c.horizontal_m[0] == pytest.approx(500.0) and c.vertical_m[0] == pytest.approx(12.0)


def test_cpa_clipped_to_horizon_and_to_now() -> None:
    c = cpa(np.array([[1000.0, 0.0, 0.0], [1000.0, 0.0, 0.0]]), np.array([[-10.0, 0.0, 0.0], [10.0, 0.0, 0.0]]), 30.0)
    assert c.t_s.tolist() == [30.0, 0.0]  # closing: at the horizon; diverging: now
    assert c.distance_m.tolist() == pytest.approx([700.0, 1000.0])
