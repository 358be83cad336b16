"""Scenario files: what is flown (route, schedule, sensor, intruders), validated strictly on load.

An intruder is placed either explicitly (position, altitude, speed, course, appearance time) or
as an *encounter*: it meets the ownship at a conflict location (L1..L4) from a direction
relative to the route, at the time the ownship's reference flight passes there, so that one
file gives the same geometry for every configuration. See ``docs/scenarios.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from uamcas_mav.islands import Islands
from uamcas_mav.islands.reader import Table, load_toml

Direction = Literal["right", "left", "head-on", "same-direction"]
DIRECTIONS: tuple[str, ...] = ("right", "left", "head-on", "same-direction")


@dataclass(frozen=True)
class Encounter:
    location: str
    direction: Direction
    speed_m_s: float
    miss_m: float  # lateral miss distance if nobody manoeuvres, + to the ownship's right
    altitude_m: float  # above the take-off vertiport
    lead_s: float  # the intruder appears this long before the meeting
    miss_caution: float | None = None  # instead of miss_m: a fraction of the configuration's caution radius

    def miss_for(self, caution_m: float) -> float:
        """The lateral miss for a configuration: one file, the same geometry relative to every envelope."""
        return self.miss_m if self.miss_caution is None else self.miss_caution * caution_m


@dataclass(frozen=True)
class ExplicitPlacement:
    lat_deg: float
    lon_deg: float
    altitude_m: float
    speed_m_s: float
    course_deg: float
    climb_m_s: float
    appear_s: float


@dataclass(frozen=True)
class CsvPlacement:
    path: Path  # resolved against the scenario file's folder
    time_offset_s: float


@dataclass(frozen=True)
class IntruderEntry:
    track_id: int
    class_name: str
    behaviour: Literal["predictable", "unpredictable", "erratic"]
    placement: Encounter | ExplicitPlacement | CsvPlacement


@dataclass(frozen=True)
class Sensor:
    range_m: float = 6000.0
    rate_hz: float = 10.0
    position_sigma_m: float = 0.0
    velocity_sigma_m_s: float = 0.0
    latency_s: float = 0.0
    dropout_p: float = 0.0


@dataclass(frozen=True)
class Scenario:
    path: str
    name: str
    description: str
    kind: Literal["reference", "ground", "airborne"]
    spec_row: int | None
    route: str
    departure_s: float
    ground_check: bool
    sensor: Sensor
    intruders: tuple[IntruderEntry, ...] = field(default=())


def load_scenario(path: Path | str, islands: Islands) -> Scenario:
    path = Path(path)
    root = Table(load_toml(path), str(path))
    s = root.table("scenario")
    geo = islands.geography
    scenario_kwargs = dict(
        name=s.str("name"),
        description=s.str("description", default=""),
        kind=s.str("kind", choices=("reference", "ground", "airborne")),
        spec_row=s.int("spec_row", min=1) if s.has("spec_row") else None,
        route=s.str("route", choices=tuple(geo.routes)),
        departure_s=s.float("departure_s", default=0.0, min=0.0),
        ground_check=s.bool("ground_check", default=True),
    )
    s.done()
    sensor = Sensor()
    if root.has("sensor"):
        t = root.table("sensor")
        sensor = Sensor(
            range_m=t.float("range_m", default=sensor.range_m, min=0.0, exclusive_min=True),
            rate_hz=t.float("rate_hz", default=sensor.rate_hz, min=0.0, exclusive_min=True, max=100.0),
            position_sigma_m=t.float("position_sigma_m", default=0.0, min=0.0),
            velocity_sigma_m_s=t.float("velocity_sigma_m_s", default=0.0, min=0.0),
            latency_s=t.float("latency_s", default=0.0, min=0.0, max=10.0),
            dropout_p=t.float("dropout_p", default=0.0, min=0.0, max=1.0),
        )
        t.done()
    intruders = []
    seen_ids: set[int] = set()
    for t in root.array_of_tables("intruders", required=False):
        tid = t.int("id", min=1)
        if tid in seen_ids:
            raise t.error("id", f"duplicate intruder id {tid}")
        seen_ids.add(tid)
        class_name = t.str("class", choices=tuple(islands.intruders.classes))
        behaviour = t.str("behaviour", choices=("predictable", "unpredictable", "erratic"))
        if behaviour == "erratic" and class_name != "bird":
            raise t.error("behaviour", "erratic (pursuit with a stoop) is a bird's behaviour")
        placement: Encounter | ExplicitPlacement | CsvPlacement
        cls = islands.intruders.classes[class_name]
        if t.has("trajectory"):
            placement = CsvPlacement(path.parent / t.str("trajectory"), t.float("time_offset_s", default=0.0))
        elif t.has("encounter"):
            e = t.table("encounter")
            if e.has("miss_m") and e.has("miss_caution"):
                raise e.error("miss_caution", "give miss_m or miss_caution, not both")
            placement = Encounter(
                location=e.str("location", choices=tuple(geo.locations)),
                direction=e.str("direction", choices=DIRECTIONS),  # type: ignore[arg-type]
                speed_m_s=e.float("speed_m_s", min=cls.min_speed_m_s, max=cls.max_speed_m_s),
                miss_m=e.float("miss_m", default=0.0),
                miss_caution=e.float("miss_caution", min=-5.0, max=5.0) if e.has("miss_caution") else None,
                altitude_m=e.float("altitude_m", default=geo.cruise_altitude_m, min=0.0),
                lead_s=e.float("lead_s", default=120.0, min=0.0, exclusive_min=True),
            )
            e.done()
        else:
            lat, lon = t.float_pair("position")
            placement = ExplicitPlacement(
                lat_deg=lat,
                lon_deg=lon,
                altitude_m=t.float("altitude_m", min=0.0),
                speed_m_s=t.float("speed_m_s", min=cls.min_speed_m_s, max=cls.max_speed_m_s),
                course_deg=t.float("course_deg", min=0.0, max=360.0),
                climb_m_s=t.float("climb_m_s", default=0.0),
                appear_s=t.float("appear_s", default=0.0, min=0.0),
            )
        t.done()
        intruders.append(IntruderEntry(tid, class_name, behaviour, placement))  # type: ignore[arg-type]
    root.done()
    return Scenario(path=str(path), sensor=sensor, intruders=tuple(intruders), **scenario_kwargs)  # type: ignore[arg-type]
