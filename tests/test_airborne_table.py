"""Every row of SPEC's airborne table x every configuration: manoeuvre sequence and phase times.

Expected times come from the truth geometry the harness records (not from the engine): DETECT
at the first sight, TACTICAL when the 3 s DETECT window ends, EMERGENCY on the first step the
intruder is inside the warning envelope, DIVERTING one health check after it left it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from tests.conftest import CONFIGS
from tests.harness import DT_S, Log, place, run, start_state, ungated
from uamcas_mav.core.airborne import AirborneEngine
from uamcas_mav.core.outputs import (
    AlertLevel,
    Continue,
    DescendAndHover,
    DivertTo,
    Hover,
    ParallelOffset,
    ResumeRoute,
    TurnTo,
)
from uamcas_mav.geo.cpa import cpa_scalar
from uamcas_mav.islands.configurations import COLLISION, WARNING

pytestmark = pytest.mark.batch


@dataclass(frozen=True)
class Row:
    number: int
    kind: str
    unpredictable: bool
    location: str
    direction: str
    emergency: type | None  # the emergency manoeuvre's type, None for predictable rows
    emergency_side: str | None = None
    divert_to: str | None = None


ROWS = [
    Row(1, "drone", False, "L1", "right", None),
    Row(2, "drone", True, "L1", "right", TurnTo, "left", "V3"),
    Row(3, "drone", False, "L1", "left", None),
    Row(4, "drone", True, "L1", "left", TurnTo, "right", "V3"),
    Row(5, "drone", False, "L1", "head-on", None),
    Row(6, "drone", True, "L1", "head-on", TurnTo, "right", "V3"),
    Row(7, "drone", False, "L1", "same-direction", None),
    Row(8, "drone", True, "L1", "same-direction", ParallelOffset, "right", "V3"),
    Row(9, "bird", False, "L1", "head-on", None),
    Row(10, "bird", True, "L1", "head-on", TurnTo, "right", "V3"),
    Row(11, "drone", True, "L2", "head-on", TurnTo, "right", "V2"),
    Row(12, "drone", True, "L3", "head-on", TurnTo, "right", "V2"),
    Row(13, "drone", True, "L4", "head-on", TurnTo, "right", "V3"),
    Row(14, "bird", True, "L1", "head-on", TurnTo, "right", "V3"),
]


def tactical_type(row: Row, config: str) -> type:
    if row.kind == "bird":
        return DescendAndHover
    return {
        "right": Hover,
        "left": Continue,
        "same-direction": ParallelOffset,
        "head-on": DescendAndHover if config in ("multicopter", "lift_cruise") else TurnTo,
    }[row.direction]


def velocity_after(action: type, own, islands, config: str) -> np.ndarray:
    """The ideal-response ownship's velocity once it flies the tactical action."""
    cfg = islands.configurations[config]
    c = own.route_course_rad
    if action in (Hover, DescendAndHover):
        return np.zeros(3)
    if action is Continue:
        return own.vel.copy()
    turn = islands.manoeuvres.airborne.turn_angle_rad if action is TurnTo else math.radians(30)
    return cfg.cruise_m_s * np.array([math.sin(c + turn), math.cos(c + turn), 0.0])


def planned_miss(islands, own, row: Row, config: str, code: int, speed: float) -> float:
    """The smallest miss distance (from a grid) at which the intruder passes outside the warning
    envelope both if nobody manoeuvres and once the ownship flies the table's tactical action,
    computed from geometry alone: the predictable rows are those the tactical action resolves.
    """
    cfg = islands.configurations[config]
    action = tactical_type(row, config)
    after = islands.configurations.vertical_envelope if action in (Hover, DescendAndHover) else cfg.envelope
    window = islands.intruders.tracking.detect_window_s
    v_after = velocity_after(action, own, islands, config)
    for miss in np.linspace(0.0, 0.95 * cfg.envelope.caution_m, 96):
        i = place(own, 1, code, row.direction, speed, cfg.envelope.caution_m - 1.0, float(miss), False, 0.0)
        rel = (i.pos + i.vel * window) - (own.pos + own.vel * window)
        c = cpa_scalar(tuple(rel), tuple(i.vel - v_after))
        if c.horizontal_m > 1.1 * after.warning_m:
            return float(miss)
    raise AssertionError(f"no encounter geometry for row {row.number} / {config}")


def fly_row(islands, row: Row, config: str) -> tuple[AirborneEngine, Log]:
    cfg = islands.configurations[config]
    vertical = islands.configurations.vertical_envelope
    own = start_state(islands, config, row.location)
    cls = islands.intruders.classes[row.kind]
    miss = planned_miss(islands, own, row, config, cls.code, cls.typical_speed_m_s)
    # Row 14: the bird keeps closing into the collision envelope; the others stop inside warning.
    stop = 20.0 if row.number == 14 else 0.8 * vertical.warning_m
    intruder = place(
        own,
        1,
        cls.code,
        row.direction,
        cls.typical_speed_m_s,
        cfg.envelope.caution_m - 1.0,
        miss,
        row.unpredictable,
        stop,
    )
    engine = AirborneEngine(ungated(islands), config)  # the scripted pursuer keeps pace with the ownship
    return engine, run(engine, own, [intruder], islands, until_s=900.0)


def truth_levels(islands, config: str, log: Log) -> np.ndarray:
    """Envelope level of the intruder at every step, from truth, with the envelope for the own speed."""
    cfg = islands.configurations[config]
    configs = islands.configurations
    out = []
    for rel, speed in zip(log.rel, log.own_speed, strict=True):
        env = configs.vertical_envelope if speed < configs.hover_speed_m_s else cfg.envelope
        out.append(int(env.levels(np.hypot(rel[:, 0], rel[:, 1]), rel[:, 2])[0]))
    return np.array(out)


@pytest.mark.parametrize("config", CONFIGS)
@pytest.mark.parametrize("row", ROWS, ids=lambda r: f"row{r.number:02d}")
def test_airborne_row(islands, row: Row, config: str) -> None:
    engine, log = fly_row(islands, row, config)
    window = islands.intruders.tracking.detect_window_s
    changes = log.changes()
    kinds = [type(m) for m in log.manoeuvres()]

    # DETECT from the first sight; TACTICAL when the DETECT window has passed, with the table's action.
    assert changes[0] == (0.0, "detect")
    assert changes[1] == (pytest.approx(window), "tactical")
    assert kinds[0] is tactical_type(row, config)
    first = log.manoeuvres()[0]
    if isinstance(first, TurnTo):
        assert first.side == "right"
    if isinstance(first, DescendAndHover):
        # 800 ft, or lower so that the intruder (at 1,000 ft) is above the warning half-height.
        assert first.alt_m <= islands.manoeuvres.airborne.descend_alt_m
        assert 304.8 - first.alt_m > islands.configurations.vertical_envelope.warning_half_height_m

    levels = truth_levels(islands, config, log)
    t = np.array(log.t)
    if row.emergency is None:
        assert max(levels) < WARNING, "a predictable intruder must stay outside the warning envelope"
        phases = [p for _, p in changes]
        assert phases[:3] == ["detect", "tactical", "recovering"] and phases[-1] == "clear"
        assert not {"emergency", "collision", "diverting"} & set(phases)
        assert kinds[1] is ResumeRoute and kinds[-1] is ResumeRoute
        # Once the intruder has passed, it may be met again in another geometry (e.g. now on our left,
        # inside the caution radius while we pass it): that is a new tactical decision, never an emergency.
        # De-escalation only after the hold time (and only once clear).
        t_rec = log.first_time("recovering")
        assert t_rec is not None and t_rec - window >= islands.manoeuvres.airborne.clear_hold_s
        return

    # Unpredictable: emergency on the very step the intruder enters the warning envelope.
    k_warn = int(np.argmax(levels >= WARNING))
    assert levels[k_warn] >= WARNING
    expected = "collision" if levels[k_warn] == COLLISION else "emergency"
    assert log.first_time(expected) == pytest.approx(t[k_warn])
    emergency = [m for m in log.manoeuvres() if type(m) is row.emergency][-1]
    assert getattr(emergency, "side", None) == row.emergency_side
    if isinstance(emergency, ParallelOffset):
        assert emergency.offset_m == pytest.approx(2 * islands.manoeuvres.airborne.parallel_offset_m)

    # Diversion to the nearest vertiport, one health check after leaving the warning envelope.
    k_out = k_warn + int(np.argmax(levels[k_warn:] < WARNING))
    t_div = log.first_time("diverting")
    assert t_div is not None
    assert t_div == pytest.approx(t[k_out] + islands.manoeuvres.airborne.health_check_s, abs=DT_S / 2)
    divert = [m for m in log.manoeuvres() if isinstance(m, DivertTo)]
    assert [d.vertiport for d in divert] == [row.divert_to]
    assert [p for _, p in changes][-1] == "diverting"

    if row.number == 14:
        # The erratic bird still hits: one collision event, alerted on the first step inside.
        k_col = int(np.argmax(levels == COLLISION))
        assert levels[k_col] == COLLISION
        assert engine.collision_events == 1
        alerts = [a for r in log.results for a in r.alerts if a.level is AlertLevel.COLLISION]
        assert [a.t_s for a in alerts] == [pytest.approx(t[k_col])]
        assert "collision" in [p for _, p in changes]
    else:
        assert max(levels) < COLLISION
        assert engine.collision_events == 0
    assert math.isfinite(t_div)
