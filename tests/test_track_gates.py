"""The track table's plausibility gates (core, sans-IO): a report farther from its track's last position
than the class's fastest speed allows in the time between (``jump``), and a track faster than its class
can fly (``class_speed``), are dropped and counted; the track stays on its last plausible state. The
same in the steady path (every live track in one batch) and the merge path (some of them)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from uamcas_mav.core.inputs import TrackBatch
from uamcas_mav.core.tracks import TrackTable
from uamcas_mav.islands import load_islands

ISLANDS = load_islands()
TR = ISLANDS.intruders.tracking
DRONE, BIRD = ISLANDS.intruders.classes["drone"], ISLANDS.intruders.classes["bird"]
DRONE_FASTEST = max(DRONE.max_speed_m_s, DRONE.dive_m_s, DRONE.stoop_m_s) * TR.speed_gate_factor


def report(ids, t, x, y=0.0, z=300.0, speed=15.0, course=0.0, vz=0.0, code=DRONE.code) -> TrackBatch:
    return TrackBatch.of(ids, t, x, y, z, speed, course, vz, code)


def table_with(ids, x) -> TrackTable:
    table = TrackTable(ISLANDS.intruders)
    table.ingest(report(ids, 0.0, x), 0.0)
    assert table.size == len(ids)
    return table


def test_a_jump_is_dropped_and_the_track_keeps_its_last_state() -> None:
    table = table_with([1], [0.0])
    table.ingest(report([1], 0.1, [20_000.0]), 0.1)  # 20 km in 0.1 s: steady path (the one live track)
    assert table.drops["jump"] == 1 and table.pos[0, 0] == 0.0 and table.t_obs[0] == 0.0
    table.ingest(report([1], 0.2, [3.0]), 0.2)  # where a drone can be: taken
    assert table.pos[0, 0] == 3.0 and table.drops["jump"] == 1


def test_a_jump_in_a_partial_batch_is_dropped_too() -> None:
    table = table_with([1, 2, 3], [0.0, 1000.0, 2000.0])
    table.ingest(report([2, 4], 0.1, [9_000.0, 5_000.0]), 0.1)  # merge path: track 2 jumps, track 4 is new
    assert table.drops["jump"] == 1
    assert table.pos[table.row_of(2), 0] == 1000.0 and table.row_of(4) is not None


def test_a_flapping_id_stays_where_it_was_first_plausible() -> None:
    table = table_with([7], [0.0])
    for k in range(1, 41):  # 20 km back and forth at 10 Hz
        table.ingest(report([7], k * 0.1, [20_000.0 if k % 2 else 1.0 * k]), k * 0.1)
    assert table.drops["jump"] == 20 and table.pos[0, 0] == 40.0


def test_the_reach_grows_with_the_time_since_the_last_report() -> None:
    reach_2s = DRONE_FASTEST * 2.0 + TR.jump_slack_m
    table = table_with([1], [0.0])
    table.ingest(report([1], 2.0, [reach_2s - 1.0]), 2.0)  # just inside: a drone could be there after 2 s
    assert table.drops["jump"] == 0 and table.pos[0, 0] == reach_2s - 1.0
    table.ingest(report([1], 2.1, [reach_2s - 1.0 + DRONE_FASTEST * 0.1 + TR.jump_slack_m + 1.0]), 2.1)
    assert table.drops["jump"] == 1  # just outside


def test_an_expired_track_comes_back_anywhere_as_a_new_track() -> None:
    table = table_with([1], [0.0])
    later = TR.max_track_age_s + 0.5
    table.expire(later)
    table.ingest(report([1], later, [20_000.0]), later)
    assert table.drops["jump"] == 0 and table.drops["expired"] == 1 and table.pos[0, 0] == 20_000.0


def test_each_class_flies_its_own_speed() -> None:
    table = TrackTable(ISLANDS.intruders)
    bird_fast = max(BIRD.max_speed_m_s, BIRD.stoop_m_s)  # an erratic bird's stoop
    table.ingest(report([1, 2, 3, 4], 0.0, [0.0, 100.0, 200.0, 300.0],
                        speed=np.array([DRONE_FASTEST + 1.0, DRONE_FASTEST - 1.0, bird_fast * 1.4, 30.0]),
                        code=np.array([DRONE.code, DRONE.code, BIRD.code, BIRD.code])), 0.0)  # fmt: skip
    assert table.drops["class_speed"] == 1 and list(table.track_id) == [2, 3, 4]
    table.ingest(report([2], 0.1, [100.0], speed=30.0, vz=-25.0), 0.1)  # each within bounds, 39 m/s in 3-D
    assert table.drops["class_speed"] == 2 and table.drops["implausible"] == 0


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(0.05, 1.0), st.floats(-30_000, 30_000), st.floats(-30_000, 30_000)),
                min_size=1, max_size=30))  # fmt: skip
def test_every_accepted_report_is_within_reach_of_the_last_accepted(steps) -> None:
    """Whatever a sensor (or an attacker) reports for one id, the table moves only as a drone can."""
    table = table_with([1], [0.0])
    t = 0.0
    last_t, last = 0.0, np.array([0.0, 0.0, 300.0])
    for dt, x, y in steps:
        t += dt
        table.ingest(report([1], t, [x], [y]), t)
        pos = table.pos[0]
        if table.t_obs[0] == t:  # taken
            assert math.dist(pos, last) <= DRONE_FASTEST * (t - last_t) + TR.jump_slack_m + 1e-6
            last_t, last = t, pos.copy()
        else:
            assert np.array_equal(pos, last)
    assert table.drops["jump"] == len(steps) - _taken(steps)


def _taken(steps) -> int:
    """How many of ``steps`` the gate takes, replayed on its own rule (an independent count)."""
    t, last_t, last, n = 0.0, 0.0, (0.0, 0.0), 0
    for dt, x, y in steps:
        t += dt
        if math.dist((x, y), last) <= DRONE_FASTEST * (t - last_t) + TR.jump_slack_m:
            last_t, last, n = t, (x, y), n + 1
    return n


@settings(max_examples=300, deadline=None)
@given(
    st.integers(2, 30),  # tracks in the table
    st.lists(
        st.tuples(
            st.integers(0, 29),  # which track
            st.floats(-0.2, 0.5),  # report time after the table's (some older: out of order)
            st.floats(-3_000.0, 3_000.0),  # east offset (some beyond reach: a jump)
            st.floats(0.0, 40.0),  # speed
            st.floats(0.0, 2 * math.pi),  # course
            st.sampled_from([DRONE.code, BIRD.code]),
        ),
        min_size=1,
        max_size=6,
        unique_by=lambda r: r[0],
    ),
    st.floats(0.0, 6.0),  # when the table's tracks were first seen, before now: some inside DETECT (votes)
)
def test_a_few_reports_merge_as_the_general_merge_does(n, reports, age) -> None:
    """``_merge_few`` (a burst's few reports of known tracks, in plain floats) leaves the table exactly as
    ``_merge`` does: positions, times, velocities, class votes and counters, bit for bit; a report of a new
    track leaves it to ``_merge``."""
    reports = sorted((r for r in reports if r[0] < n), key=lambda r: r[0])
    if not reports:
        return
    ids = np.arange(1, n + 1) * 10
    now = age + 1.0

    def table() -> TrackTable:
        t = TrackTable(ISLANDS.intruders)
        t.ingest(report(ids, age, np.arange(n) * 100.0), age)  # first seen at age ...
        t.ingest(report(ids, age + 0.5, np.arange(n) * 100.0 + 1.0), age + 0.5)  # ... and once since
        return t

    rows = [r[0] for r in reports]
    batch = TrackBatch.of(
        ids[rows], [age + 0.5 + r[1] for r in reports], [k * 100.0 + r[2] for k, r in zip(rows, reports, strict=True)],
        0.0, 300.0, [r[3] for r in reports], [r[4] for r in reports], 0.0, np.array([r[5] for r in reports]),
    )  # fmt: skip
    few, general = table(), table()
    assert few._merge_few(batch, now) is True
    general._merge(batch, np.arange(len(rows)), now)
    for name in ("track_id", "t_obs", "first_seen", "pos3", "vel3", "votes", "confirm_at"):
        assert np.array_equal(getattr(few, name), getattr(general, name)), name
    assert few.drops == general.drops and few.synced_at == general.synced_at

    unknown = TrackBatch.of([ids[-1] + 5], now, 0.0, 0.0, 300.0, 10.0, 0.0, 0.0, DRONE.code)
    t = table()
    before = (t.t_obs.copy(), t.pos3.copy(), dict(t.drops))
    assert t._merge_few(unknown, now) is False
    assert np.array_equal(t.t_obs, before[0]) and np.array_equal(t.pos3, before[1]) and t.drops == before[2]
