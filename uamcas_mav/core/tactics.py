"""The UAM-CAS decision table (SPEC section 3, paper Table 2) and the building of manoeuvres.

The engine cannot know whether an intruder is "predictable": the scenario table's rows that
differ only in behaviour share the tactical action, and the unpredictable ones are those that
go on to reach the warning envelope and get the emergency action. So the table is keyed by
intruder class and direction (and, for head-on drones, by configuration).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from uamcas_mav.core.direction import Direction, Geometry
from uamcas_mav.core.inputs import OwnState
from uamcas_mav.core.outputs import (
    Continue,
    DescendAndHover,
    Hover,
    Manoeuvre,
    ParallelOffset,
    TurnTo,
)
from uamcas_mav.geo.cpa import cpa
from uamcas_mav.islands.configurations import Configuration, Envelope
from uamcas_mav.islands.manoeuvres import AirborneParams

Action = Literal[
    "continue", "hover", "descend_and_hover", "turn_right", "turn_left", "parallel_offset", "increase_offset"
]

#: Tried in this order when the chosen action would steer into another track's warning envelope.
FALLBACKS: tuple[Action, ...] = ("hover", "descend_and_hover", "turn_right", "turn_left", "continue")


@dataclass(frozen=True)
class Rule:
    tactical: Action
    emergency: Action
    row: str  # which rows of SPEC's airborne table this rule implements


def rule_for(class_name: str, geometry: Geometry, config: Configuration) -> Rule:
    d = geometry.direction
    if class_name == "bird":
        # Rows 9, 10, 14: hover and descend to 800 ft; emergency: turn away (right unless it is on our right).
        return Rule(
            "descend_and_hover",
            "turn_left" if d is Direction.RIGHT else "turn_right",
            "9/10/14" if d is Direction.HEAD_ON else "bird (choice)",
        )
    # Drones, and unknown tracks under the drone rules.
    if d is Direction.RIGHT:
        return Rule("hover", "turn_left", "1/2")  # drone has right of way
    if d is Direction.LEFT:
        return Rule("continue", "turn_right", "3/4")  # ownship has right of way
    if d is Direction.HEAD_ON:
        return Rule(config.head_on_tactic, "turn_right", "5/6/11/12/13")
    if geometry.ahead:
        return Rule("parallel_offset", "increase_offset", "7/8")  # drone ahead has right of way
    return Rule("continue", "turn_right", "overtaken (choice)")  # we are overtaken: ownship has RoW


def predicted_velocity(
    action: Action, own: OwnState, config: Configuration, params: AirborneParams
) -> NDArray[np.float64]:
    """The velocity the ownship will settle at when flying ``action`` (for the conflict check).

    Turns and parallel offsets (which start as a turn to the right) are flown at cruise speed.
    """
    if action == "hover":
        return np.zeros(3)
    if action == "descend_and_hover":
        return np.array([0.0, 0.0, -config.descent_m_s])
    if action == "continue":
        return own.velocity()
    sign = -1.0 if action == "turn_left" else 1.0
    course = own.course_rad + sign * params.turn_angle_rad
    speed = max(own.ground_speed_m_s, config.cruise_m_s)
    return np.array([speed * math.sin(course), speed * math.cos(course), 0.0])


def within_reach(
    track_pos: NDArray[np.float64],
    track_vel: NDArray[np.float64],
    own_pos: NDArray[np.float64],
    own_speed_bound_m_s: float,
    envelope: Envelope,
    horizon_s: float,
    horizontal: NDArray[np.float64] | None = None,
) -> NDArray[np.bool_]:
    """The tracks ``conflicts`` could flag for any ownship velocity of at most ``own_speed_bound_m_s``
    horizontally: at the CPA the horizontal distance is at least today's less the closing speed's bound
    times the horizon. The rest need no CPA (1,000 tracks 20 km off: the check costs a handful).
    ``horizontal``: each track's horizontal distance from ``own_pos``, where the caller has it."""
    closing = np.hypot(track_vel[:, 0], track_vel[:, 1]) + own_speed_bound_m_s
    if horizontal is None:
        horizontal = np.hypot(track_pos[:, 0] - own_pos[0], track_pos[:, 1] - own_pos[1])
    return horizontal <= closing * horizon_s + envelope.warning_m + 1.0  # 1 m for rounding


def conflicts(
    vel: NDArray[np.float64],
    own_pos: NDArray[np.float64],
    track_pos: NDArray[np.float64],
    track_vel: NDArray[np.float64],
    envelope: Envelope,
    horizon_s: float,
) -> NDArray[np.bool_]:
    """Which tracks the ownship would bring inside its warning envelope flying at ``vel``."""
    if track_pos.shape[0] == 0:
        return np.zeros(0, bool)
    c = cpa(track_pos - own_pos, track_vel - vel, horizon_s)
    return (c.horizontal_m <= envelope.warning_m) & (c.vertical_m <= envelope.warning_half_height_m)


def build(
    action: Action,
    now_s: float,
    own: OwnState,
    track_id: int,
    track_z_m: float,
    reason: str,
    config: Configuration,
    params: AirborneParams,
    envelope: Envelope,
    origin_alt_amsl_m: float,
) -> Manoeuvre:
    if action == "continue":
        return Continue(now_s, track_id, reason)
    if action == "hover":
        return Hover(now_s, track_id, reason)
    if action == "descend_and_hover":
        return descend_target(now_s, own, track_id, track_z_m, reason, params, envelope, origin_alt_amsl_m)
    if action in ("turn_right", "turn_left"):
        side: Literal["right", "left"] = "right" if action == "turn_right" else "left"
        sign = 1.0 if side == "right" else -1.0
        course = (own.course_rad + sign * params.turn_angle_rad) % (2 * math.pi)
        return TurnTo(now_s, track_id, reason, course, side)
    offset = params.parallel_offset_m * (params.emergency_offset_factor if action == "increase_offset" else 1.0)
    return ParallelOffset(now_s, track_id, reason, offset, "right")  # SERA.3210: overtake on the right


def descend_target(
    now_s: float,
    own: OwnState,
    track_id: int,
    track_z_m: float,
    reason: str,
    params: AirborneParams,
    envelope: Envelope,
    origin_alt_amsl_m: float,
) -> DescendAndHover:
    """Descend to 800 ft (Island 4), or lower when 800 ft would leave the intruder inside the
    warning envelope's half-height (SPEC's 76 m is more than the 61 m between 1,000 and 800 ft);
    never below the minimum, never a climb, and no descent towards an intruder below us.
    """
    if track_z_m < own.z_m - envelope.collision_half_height_m:
        return DescendAndHover(
            now_s, track_id, reason + "; intruder below: hover without descent", own.z_m, own.z_m + origin_alt_amsl_m
        )
    clear_below = track_z_m - envelope.warning_half_height_m - params.vertical_margin_m
    alt = min(own.z_m, max(params.min_descend_alt_m, min(params.descend_alt_m, clear_below)))
    return DescendAndHover(now_s, track_id, reason, alt, alt + origin_alt_amsl_m)
