"""Island 3: intruder classes, their kinematic bounds, and how tracks are trusted and aged."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from uamcas_mav.islands.reader import Table, load_toml


@dataclass(frozen=True)
class IntruderClass:
    name: str  # "drone", "bird", "unknown"
    code: int  # the number carried on the wire and in track batches
    min_speed_m_s: float
    typical_speed_m_s: float
    max_speed_m_s: float
    size_m: float


@dataclass(frozen=True)
class Tracking:
    detect_window_s: float
    max_track_age_s: float
    max_plausible_speed_m_s: float
    max_plausible_climb_m_s: float
    own_state_max_age_s: float


@dataclass(frozen=True)
class Intruders:
    classes: dict[str, IntruderClass]
    tracking: Tracking

    def by_code(self) -> dict[int, IntruderClass]:
        return {c.code: c for c in self.classes.values()}


def load_intruders(path: Path) -> Intruders:
    root = Table(load_toml(path), str(path))
    classes: dict[str, IntruderClass] = {}
    for name, t in root.tables("classes"):
        c = IntruderClass(
            name=name,
            code=t.int("code", min=0),
            min_speed_m_s=t.float("min_speed_m_s", min=0.0),
            typical_speed_m_s=t.float("typical_speed_m_s", min=0.0),
            max_speed_m_s=t.float("max_speed_m_s", min=0.0, exclusive_min=True),
            size_m=t.float("size_m", min=0.0, exclusive_min=True),
        )
        if not c.min_speed_m_s <= c.typical_speed_m_s <= c.max_speed_m_s:
            raise t.error("typical_speed_m_s", "need min_speed_m_s <= typical_speed_m_s <= max_speed_m_s")
        t.done()
        classes[name] = c
    for required in ("drone", "bird", "unknown"):
        if required not in classes:
            raise root.error(f"classes.{required}", "missing required intruder class")
    codes = [c.code for c in classes.values()]
    if len(set(codes)) != len(codes):
        raise root.error("classes", f"class codes must be unique, got {codes}")
    tr = root.table("tracking")
    tracking = Tracking(
        detect_window_s=tr.float("detect_window_s", min=0.0),
        max_track_age_s=tr.float("max_track_age_s", min=0.0, exclusive_min=True),
        max_plausible_speed_m_s=tr.float("max_plausible_speed_m_s", min=0.0, exclusive_min=True),
        max_plausible_climb_m_s=tr.float("max_plausible_climb_m_s", min=0.0, exclusive_min=True),
        own_state_max_age_s=tr.float("own_state_max_age_s", min=0.0, exclusive_min=True),
    )
    tr.done()
    root.done()
    return Intruders(classes, tracking)
