"""Direction classes (SPEC 3.2) and right of way (SERA.3210), and the shipped scenario files."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uamcas_mav.core.direction import Direction, _wrap_pi, classify, intruder_has_right_of_way
from uamcas_mav.geo.frame import course_of, wrap_pi
from uamcas_mav.islands.manoeuvres import DirectionParams
from uamcas_mav.runner.inprocess import fly
from uamcas_mav.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent


def velocity(course_deg: float, speed: float = 15.0) -> tuple[float, float]:
    c = math.radians(course_deg)
    return speed * math.sin(c), speed * math.cos(c)


@pytest.mark.parametrize(
    ("rel_xy", "course_deg", "expected"),
    [
        ((1000.0, 3000.0), 270.0, Direction.RIGHT),  # on our right, crossing right to left
        ((-30.0, 3000.0), 270.0, Direction.RIGHT),  # nearly dead ahead (a hair left), still crossing from the right
        ((-1000.0, 3000.0), 90.0, Direction.LEFT),
        ((30.0, 3000.0), 90.0, Direction.LEFT),
        ((0.0, 3000.0), 180.0, Direction.HEAD_ON),
        ((0.0, 3000.0), 10.0, Direction.SAME),
    ],
)
def test_direction_classes(islands, rel_xy, course_deg, expected) -> None:
    g = classify(0.0, *rel_xy, *velocity(course_deg), islands.manoeuvres.direction)
    assert g.direction is expected


def test_right_of_way(islands) -> None:
    p = islands.manoeuvres.direction
    assert intruder_has_right_of_way(classify(0.0, 1000.0, 3000.0, *velocity(270.0), p))  # drone on the right
    assert not intruder_has_right_of_way(classify(0.0, -1000.0, 3000.0, *velocity(90.0), p))
    assert intruder_has_right_of_way(classify(0.0, 0.0, 3000.0, *velocity(5.0), p))  # we overtake it
    assert not intruder_has_right_of_way(classify(0.0, 0.0, -3000.0, *velocity(5.0, 90.0), p))  # it overtakes us


def test_every_shipped_scenario_loads(islands) -> None:
    files = sorted((ROOT / "scenarios").rglob("*.toml"))
    assert len(files) >= 4
    for f in files:
        assert load_scenario(f, islands).name


def test_shipped_ground_hold_scenario(islands) -> None:
    scenario = load_scenario(ROOT / "scenarios/ground/02_overhead_hold_300s.toml", islands)
    result = fly(islands, scenario, "vectored_thrust")
    assert [e.action for e in result.events if e.phase == "ground"] == [
        "HoldOnGround until 360 s",
        "DepartOnRoute route1 (ground delay 300 s)",
    ]
    assert result.ground_delay_s == 300.0 and result.destination == "V2"


finite = st.floats(-1e5, 1e5, allow_nan=False)


@settings(max_examples=500, deadline=None)
@given(finite, finite, st.floats(0.0, 2 * math.pi), finite, finite)
def test_classify_in_floats_is_the_array_arithmetic(x, y, course, ve, vn) -> None:
    """``classify`` works in plain floats (an encounter's first step is on the decision's path); its
    bearings are bit for bit those of ``geo.frame``'s array functions, which the rest of the core uses."""
    for a, b in ((x, y), (ve, vn)):
        assert _wrap_pi(math.atan2(a, b) % (2 * math.pi) - course) == float(wrap_pi(float(course_of(a, b)) - course))


def test_classify_bearing_sign() -> None:
    """The relative bearing is + to the right of the course, in (-pi, pi]."""
    params = DirectionParams(stationary_speed_m_s=1.0, head_on_min_rad=math.radians(150), same_direction_max_rad=0.5)
    assert classify(0.0, 100.0, 100.0, 0.0, 0.0, params).relative_bearing_rad == pytest.approx(math.pi / 4)
    assert classify(0.0, -100.0, -100.0, 0.0, 0.0, params).relative_bearing_rad == pytest.approx(-3 * math.pi / 4)
    assert classify(math.pi / 2, 0.0, -100.0, 0.0, 0.0, params).relative_bearing_rad == pytest.approx(math.pi / 2)
