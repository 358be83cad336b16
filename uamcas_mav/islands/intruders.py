"""Island 3: intruder classes, their kinematic bounds, how tracks are trusted and aged, and how the
simulated intruders behave (the unpredictable pursuit, the birds' reactions)."""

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
    accel_m_s2: float  # pursuit: the largest change of velocity per second
    climb_m_s: float
    dive_m_s: float
    stoop_m_s: float  # erratic birds: speed in a stoop onto a target below (0: the class does not stoop)


@dataclass(frozen=True)
class Tracking:
    detect_window_s: float
    max_track_age_s: float
    max_plausible_speed_m_s: float
    max_plausible_climb_m_s: float
    own_state_max_age_s: float
    speed_gate_factor: float = 1.5  # a track faster than this times its class's fastest (dive, stoop) is dropped
    jump_slack_m: float = 150.0  # a report may land this far beyond where the class's speed could have taken it
    suspect_confirm_s: float = 2.0  # a suspect track drives a manoeuvre only after this long of plausible reports
    burst_new_tracks: int = 20  # more new ids than this within burst_window_s: the ones beyond are suspect
    burst_window_s: float = 1.0


@dataclass(frozen=True)
class Pursuit:
    """An unpredictable intruder's pursuit (docs/scenarios.md, "Intruder behaviours")."""

    pursue_caution_factor: float
    persistence_s: float
    give_up_range_m: float
    lead_limit_s: float


@dataclass(frozen=True)
class BirdReaction:
    """Island 3 (bird strike reports): shares of dive / climb when an aircraft comes close, and how hard."""

    range_m: float = 600.0
    dive_p: float = 0.27
    climb_p: float = 0.17
    dive_m_s: float = 6.0
    climb_m_s: float = 3.0


@dataclass(frozen=True)
class Intruders:
    classes: dict[str, IntruderClass]
    tracking: Tracking
    pursuit: Pursuit
    birds: BirdReaction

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
            accel_m_s2=t.float("accel_m_s2", min=0.0, exclusive_min=True),
            climb_m_s=t.float("climb_m_s", min=0.0),
            dive_m_s=t.float("dive_m_s", min=0.0),
            stoop_m_s=t.float("stoop_m_s", default=0.0, min=0.0),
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
        speed_gate_factor=tr.float("speed_gate_factor", default=1.5, min=1.0),
        jump_slack_m=tr.float("jump_slack_m", default=150.0, min=0.0),
        suspect_confirm_s=tr.float("suspect_confirm_s", default=2.0, min=0.0),
        burst_new_tracks=tr.int("burst_new_tracks", default=20, min=1),
        burst_window_s=tr.float("burst_window_s", default=1.0, min=0.0, exclusive_min=True),
    )
    tr.done()
    u = root.table("unpredictable")
    pursuit = Pursuit(
        pursue_caution_factor=u.float("pursue_caution_factor", min=0.0),
        persistence_s=u.float("persistence_s", min=0.0),
        give_up_range_m=u.float("give_up_range_m", min=0.0, exclusive_min=True),
        lead_limit_s=u.float("lead_limit_s", min=0.0),
    )
    u.done()
    b = root.table("birds")
    birds = BirdReaction(
        range_m=b.float("reaction_range_m", min=0.0),
        dive_p=b.float("dive_p", min=0.0, max=1.0),
        climb_p=b.float("climb_p", min=0.0, max=1.0),
        dive_m_s=b.float("dive_m_s", min=0.0),
        climb_m_s=b.float("climb_m_s", min=0.0),
    )
    if birds.dive_p + birds.climb_p > 1.0:
        raise b.error("climb_p", "dive_p + climb_p must not exceed 1")
    b.done()
    root.done()
    return Intruders(classes, tracking, pursuit, birds)
