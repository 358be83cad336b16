"""Several tracks at once (SPEC 3.7) and the hover time-out (the paper's open question)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.harness import place, run, start_state
from tests.test_airborne_table import ROWS, planned_miss
from uamcas_mav.core.airborne import JUDGE_ALL_UP_TO, AirborneEngine
from uamcas_mav.core.inputs import OwnState, TrackBatch
from uamcas_mav.core.outputs import AlertLevel, Hover, TurnTo
from uamcas_mav.core.phases import Phase

pytestmark = pytest.mark.batch

V = 78.0  # vectored thrust cruise, flying north along x = 0
Z = 304.8


def own(t: float) -> OwnState:
    return OwnState(t, 0.0, V * t, Z, 0.0, V, 0.0, 0.0, False, 0.0)


def fly(engine: AirborneEngine, tracks: list[tuple[int, np.ndarray, np.ndarray]], until_s: float):
    """Straight flight north; tracks (id, position at t=0, velocity) at constant velocity."""
    results = []
    for k in range(int(until_s * 10) + 1):
        t = k / 10
        p = [p0 + v * t for _, p0, v in tracks]
        v = [v for _, _, v in tracks]
        b = TrackBatch.of(
            [i for i, _, _ in tracks],
            t,
            [q[0] for q in p],
            [q[1] for q in p],
            [q[2] for q in p],
            [math.hypot(w[0], w[1]) for w in v],
            [math.atan2(w[0], w[1]) % (2 * math.pi) for w in v],
            0.0,
            1,
        )
        results.append(engine.step(t, own(t), b))
    return results


def test_the_most_urgent_track_drives(islands) -> None:
    engine = AirborneEngine(islands, "vectored_thrust")
    head_on = (1, np.array([0.0, 3000.0, Z]), np.array([0.0, -15.0, 0.0]))  # inside caution, closing
    close = (2, np.array([1200.0, 500.0, Z]), np.array([-10.0, 0.0, 0.0]))  # inside warning (1,545 m)
    results = fly(engine, [head_on, close], 0.0)
    assert results[-1].phase is Phase.EMERGENCY
    assert results[-1].driving_track == 2


def test_no_manoeuvre_into_another_tracks_warning_envelope(islands) -> None:
    engine = AirborneEngine(islands, "vectored_thrust")
    # Track 1: a drone head-on, trusted when it is inside caution -> the tilt/vectored tactic is "turn right".
    head_on = (1, np.array([0.0, 3300.0, Z]), np.array([0.0, -15.0, 0.0]))
    # Track 2: a hovering drone ahead-right, outside the caution envelope, where a 45 deg right turn would go.
    ahead_right = (2, np.array([2300.0, 2600.0, Z]), np.zeros(3))
    results = fly(engine, [head_on, ahead_right], 3.0)
    first = next(m for r in results for m in r.manoeuvres)
    assert results[-1].phase is Phase.TACTICAL and results[-1].driving_track == 1
    assert isinstance(first, Hover), first
    alerts = [a.reason for r in results for a in r.alerts if a.level is AlertLevel.INFO]
    assert "turn_right would enter another track's warning envelope: flying hover" in alerts
    # Without track 2 the same encounter turns right.
    alone = AirborneEngine(islands, "vectored_thrust")
    first_alone = next(m for r in fly(alone, [head_on], 3.0) for m in r.manoeuvres)
    assert isinstance(first_alone, TurnTo) and first_alone.side == "right"


def test_hover_timeout_ends_in_a_heading_change_away(islands) -> None:
    timeout = 20.0
    airborne = dataclasses.replace(islands.manoeuvres.airborne, hover_timeout_s=timeout)
    custom = dataclasses.replace(islands, manoeuvres=dataclasses.replace(islands.manoeuvres, airborne=airborne))
    row = ROWS[0]  # drone from the right: hover
    config = "vectored_thrust"
    own_state = start_state(custom, config, row.location)
    cls = custom.intruders.classes[row.kind]
    miss = planned_miss(custom, own_state, row, config, cls.code, cls.typical_speed_m_s)
    intruder = place(
        own_state,
        1,
        cls.code,
        row.direction,
        cls.typical_speed_m_s,
        custom.configurations[config].envelope.caution_m - 1.0,
        miss,
        False,
        0.0,
    )
    log = run(AirborneEngine(custom, config), own_state, [intruder], custom, until_s=120.0)
    ms = log.manoeuvres()
    assert isinstance(ms[0], Hover)
    turn = ms[1]
    assert isinstance(turn, TurnTo) and turn.side == "left"  # away from a drone on our right
    assert turn.t_s == ms[0].t_s + timeout
    assert any("hover time-out" in a.reason for r in log.results for a in r.alerts)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.tuples(st.floats(0.0, 1.0), *[st.floats(-1_500, 1_500)] * 2, st.floats(-200, 200),
                       *[st.floats(-60, 60)] * 3), min_size=1, max_size=30),
    st.tuples(st.floats(-80, 80), st.floats(-80, 80), st.floats(-5, 5)),
    st.floats(1.0, 120.0),
)  # fmt: skip

def test_a_track_out_of_reach_never_conflicts(tracks, own_vel, horizon_s) -> None:
    """The conflict check's prefilter is sound: for any ownship velocity within the speed bound, a track
    it leaves out is one ``conflicts`` does not flag. Each track is placed to pass ``miss`` from the
    ownship at a time within the horizon, so that many are conflicts, some of them from afar."""
    from uamcas_mav.core.tactics import conflicts, within_reach
    from uamcas_mav.islands import load_islands

    env = load_islands().configurations["vectored_thrust"].envelope
    a = np.array(tracks)
    own_pos, v = np.array([10.0, -20.0, 300.0]), np.array(own_vel)
    t_pass, miss, vel = a[:, :1] * horizon_s, a[:, 1:4], a[:, 4:]
    pos = own_pos + (v - vel) * t_pass + miss  # where it is now, to be at own + miss at t_pass
    flagged = conflicts(v, own_pos, pos, vel, env, horizon_s)
    reach = within_reach(pos, vel, own_pos, math.hypot(v[0], v[1]), env, horizon_s)
    assert not (flagged & ~reach).any()


@settings(max_examples=80, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.one_of(st.floats(0.0, 2.5), st.floats(0.85, 1.15)),  # range, in caution reaches (and at its edge)
            st.floats(0.0, 2 * math.pi), st.one_of(st.floats(-2.0, 2.0), st.floats(-1.1, 1.1)),  # bearing, dz
            st.floats(0.0, 24.0), st.floats(0.0, 2 * math.pi),  # speed (a drone's gate: 25 m/s), course
        ),
        min_size=1, max_size=20,
    ),
    st.sampled_from(["vectored_thrust", "multicopter", "lift_cruise"]),
    st.sampled_from([0, JUDGE_ALL_UP_TO]),
)  # fmt: skip
def test_the_threats_are_every_track_s_judged_in_full(islands, scene, configuration, judge_all_up_to) -> None:
    """The engine judges the envelopes only for the tracks within the caution envelope's reach (a small
    table whole: both ways drawn); what it finds must be what judging every track in full finds (the
    level, the closing rule) and the track it acts on the most urgent of them all."""
    engine = AirborneEngine(islands, configuration)
    engine._judge_all_up_to = judge_all_up_to
    env0 = islands.configurations[configuration].envelope
    tracks = []
    for k, (r, b, dz, speed, course) in enumerate(scene):
        p0 = np.array([r * env0.caution_reach_m * math.sin(b), r * env0.caution_reach_m * math.cos(b) + 400.0,
                       Z + dz * env0.caution_half_height_m])  # fmt: skip
        tracks.append((k + 1, p0, np.array([speed * math.sin(course), speed * math.cos(course), 0.0])))
    results = fly(engine, tracks, until_s=3.6)  # past the DETECT window: every track trusted
    ids = np.array([i for i, _, _ in tracks])
    vel = np.array([v for _, _, v in tracks]).T

    def judged_in_full(t: float) -> tuple[np.ndarray, np.ndarray]:
        o = own(t)
        rel = np.array([p0 + v * t for _, p0, v in tracks]).T - np.array([[o.x_m], [o.y_m], [o.z_m]])
        horiz = np.hypot(rel[0], rel[1])
        env = engine.envelope_for(o)
        level = env.levels(horiz, rel[2], engine._ahead(env, o, rel))
        closing = (rel * (vel - np.array([[o.ve_m_s], [o.vn_m_s], [o.vu_m_s]]))).sum(axis=0)
        rng = np.hypot(horiz, rel[2])
        return level - ((level == 1) & (closing > islands.manoeuvres.airborne.closing_tolerance_m_s * rng)), rng

    threat, _ = judged_in_full(3.6)
    expected = {int(i): int(lv) for i, lv in zip(ids, threat, strict=True) if lv >= 1}
    if engine.quiet:
        assert not expected
    else:
        assert {i: lv for i, (lv, _, _) in engine.threats().items()} == expected
    acting = [(r.t_s, c) for r in results for c in r.phase_changes if c.target in (Phase.TACTICAL, Phase.EMERGENCY)]
    if acting:  # the first manoeuvre is for the most urgent track of all
        t, change = acting[0]
        threat, rng = judged_in_full(t)
        assert change.track_id == int(ids[int(np.where(threat >= 1, threat * 1e9 - rng, -np.inf).argmax())])
