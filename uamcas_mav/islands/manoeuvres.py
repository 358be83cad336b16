"""Island 4: the parameters of the ground holds and the airborne manoeuvres."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from uamcas_mav.islands.reader import Table, load_toml


@dataclass(frozen=True)
class GroundParams:
    hold_s: float
    replan_s: float


@dataclass(frozen=True)
class AirborneParams:
    turn_angle_rad: float
    parallel_offset_m: float
    emergency_offset_factor: float
    descend_alt_m: float  # above the take-off vertiport (frame z)
    vertical_margin_m: float
    min_descend_alt_m: float
    hover_timeout_s: float | None
    clear_hold_s: float
    health_check_s: float
    recovery_s: float
    closing_tolerance_m_s: float
    conflict_horizon_s: float


@dataclass(frozen=True)
class DirectionParams:
    head_on_min_rad: float
    same_direction_max_rad: float
    stationary_speed_m_s: float


@dataclass(frozen=True)
class Manoeuvres:
    ground: GroundParams
    airborne: AirborneParams
    direction: DirectionParams


def load_manoeuvres(path: Path) -> Manoeuvres:
    root = Table(load_toml(path), str(path))
    g = root.table("ground")
    ground = GroundParams(hold_s=g.float("hold_s", min=0.0), replan_s=g.float("replan_s", min=0.0))
    g.done()
    a = root.table("airborne")
    airborne = AirborneParams(
        turn_angle_rad=math.radians(a.float("turn_angle_deg", min=0.0, max=180.0, exclusive_min=True)),
        parallel_offset_m=a.float("parallel_offset_m", min=0.0, exclusive_min=True),
        emergency_offset_factor=a.float("emergency_offset_factor", min=1.0),
        descend_alt_m=a.float("descend_alt_m", min=0.0, exclusive_min=True),
        vertical_margin_m=a.float("vertical_margin_m", min=0.0),
        min_descend_alt_m=a.float("min_descend_alt_m", min=0.0),
        hover_timeout_s=a.optional_float("hover_timeout_s", min=0.0, exclusive_min=True),
        clear_hold_s=a.float("clear_hold_s", min=0.0),
        health_check_s=a.float("health_check_s", min=0.0),
        recovery_s=a.float("recovery_s", min=0.0),
        closing_tolerance_m_s=a.float("closing_tolerance_m_s", min=0.0),
        conflict_horizon_s=a.float("conflict_horizon_s", min=0.0, exclusive_min=True),
    )
    a.done()
    if airborne.min_descend_alt_m > airborne.descend_alt_m:
        raise a.error("min_descend_alt_m", "must not be above descend_alt_m")
    d = root.table("direction")
    direction = DirectionParams(
        head_on_min_rad=math.radians(d.float("head_on_min_deg", min=90.0, max=180.0)),
        same_direction_max_rad=math.radians(d.float("same_direction_max_deg", min=0.0, max=90.0)),
        stationary_speed_m_s=d.float("stationary_speed_m_s", min=0.0),
    )
    d.done()
    root.done()
    return Manoeuvres(ground, airborne, direction)
