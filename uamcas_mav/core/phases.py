"""The airborne phases of UAM-CAS and their legal transitions, as one table (h11 ``_state.py``).

Escalation (towards COLLISION) is immediate; de-escalation happens only after a hold time,
enforced by the engine. Any transition not in ``TRANSITIONS`` raises ``IllegalTransition``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from uamcas_mav.errors import IllegalTransition


class Phase(enum.Enum):
    CLEAR = "clear"
    DETECT = "detect"  # a track is being observed before its class and direction are trusted
    TACTICAL = "tactical"  # automatic manoeuvre: a trusted track inside the caution envelope
    EMERGENCY = "emergency"  # the pilot's evasive action: a track inside the warning envelope
    DIVERTING = "diverting"  # flying to the nearest vertiport after an emergency
    COLLISION = "collision"  # a track inside the collision (NMAC) envelope
    RECOVERING = "recovering"  # clear of conflict, rejoining the route


#: How urgent a phase is; a transition to a higher rank is an escalation.
RANK: dict[Phase, int] = {
    Phase.CLEAR: 0,
    Phase.RECOVERING: 0,
    Phase.DIVERTING: 0,
    Phase.DETECT: 1,
    Phase.TACTICAL: 2,
    Phase.EMERGENCY: 3,
    Phase.COLLISION: 4,
}

P = Phase
TRANSITIONS: dict[Phase, frozenset[Phase]] = {
    P.CLEAR: frozenset({P.DETECT, P.TACTICAL, P.EMERGENCY, P.COLLISION}),
    P.DETECT: frozenset({P.CLEAR, P.DIVERTING, P.RECOVERING, P.TACTICAL, P.EMERGENCY, P.COLLISION}),
    P.TACTICAL: frozenset({P.RECOVERING, P.DIVERTING, P.EMERGENCY, P.COLLISION}),
    P.EMERGENCY: frozenset({P.DIVERTING, P.COLLISION}),
    P.COLLISION: frozenset({P.EMERGENCY}),
    P.DIVERTING: frozenset({P.DETECT, P.TACTICAL, P.EMERGENCY, P.COLLISION}),
    P.RECOVERING: frozenset({P.CLEAR, P.DETECT, P.TACTICAL, P.EMERGENCY, P.COLLISION}),
}


def is_escalation(source: Phase, target: Phase) -> bool:
    return RANK[target] > RANK[source]


@dataclass(frozen=True)
class PhaseChange:
    t_s: float
    source: Phase
    target: Phase
    track_id: int | None
    reason: str


def check_transition(source: Phase, target: Phase) -> None:
    if target not in TRANSITIONS[source]:
        raise IllegalTransition(source.value, target.value)
