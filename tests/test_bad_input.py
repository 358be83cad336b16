"""Bad input to the engine: typed errors for caller misuse, counted drops for sensor garbage."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uamcas_mav.core.airborne import AirborneEngine
from uamcas_mav.core.ground import DepartureCheck
from uamcas_mav.core.inputs import OwnState, TrackBatch
from uamcas_mav.core.outputs import AlertLevel
from uamcas_mav.errors import ConfigError, EngineInputError, TimeWentBackwards
from uamcas_mav.scenario import load_scenario

OWN = OwnState(10.0, 0.0, 0.0, 304.8, 0.0, 78.0, 0.0, 0.0)


def batch(ids, t=10.0, x=0.0, y=2000.0, z=304.8, speed=15.0, course=math.pi, vz=0.0, cls=1) -> TrackBatch:
    return TrackBatch.of(ids, t, x, y, z, speed, course, vz, cls)


@pytest.fixture
def engine(islands) -> AirborneEngine:
    return AirborneEngine(islands, "vectored_thrust")


@pytest.mark.parametrize(
    ("field", "value", "reason"),
    [
        ("x", math.nan, "nonfinite"),
        ("y", math.inf, "nonfinite"),
        ("t", math.nan, "nonfinite"),
        ("speed", -1.0, "negative_speed"),
        ("speed", 500.0, "implausible"),
        ("vz", -80.0, "implausible"),
        ("cls", 7, "unknown_class"),
        ("cls", -1, "unknown_class"),
        ("t", 10.5, "future"),
        ("t", 2.0, "stale"),
    ],
)
def test_bad_track_update_is_dropped_and_counted(engine, field, value, reason) -> None:
    good = batch([1])
    bad = batch([2], **{field: value})
    merged = TrackBatch.concat(good, bad)
    result = engine.step(10.0, OWN, merged)
    assert result.counters[reason] == 1
    assert sum(v for k, v in result.counters.items() if k != "expired") == 1
    assert engine.tracks.track_id.tolist() == [1]  # the good update in the same batch is kept


def test_duplicate_ids_keep_the_newest(engine) -> None:
    b = TrackBatch.of([5, 5, 5], [9.0, 9.8, 9.5], [0.0, 10.0, 20.0], 2000.0, 304.8, 15.0, 0.0, 0.0, 1)
    r = engine.step(10.0, OWN, b)
    assert r.counters["duplicate"] == 2
    assert engine.tracks.t_obs.tolist() == [9.8]
    assert engine.tracks.pos[0, 0] == 10.0


def test_out_of_order_update_is_dropped(engine) -> None:
    engine.step(10.0, OWN, batch([3], t=9.9))
    r = engine.step(10.1, OWN, batch([3], t=9.5))
    assert r.counters["out_of_order"] == 1
    assert engine.tracks.t_obs.tolist() == [9.9]


def test_tracks_expire_after_the_maximum_age(engine, islands) -> None:
    engine.step(10.0, OWN, batch([1, 2]))
    age = islands.intruders.tracking.max_track_age_s
    own = OwnState(10.0 + age + 0.1, 0.0, 0.0, 304.8, 0.0, 78.0, 0.0, 0.0)
    r = engine.step(10.0 + age + 0.1, own, batch([2], t=10.0 + age))
    assert r.counters["expired"] == 1
    assert engine.tracks.track_id.tolist() == [2]


def test_time_going_backwards_raises(engine, islands) -> None:
    engine.step(10.0, OWN)
    with pytest.raises(TimeWentBackwards):
        engine.step(9.0, OWN)
    with pytest.raises(EngineInputError):
        engine.step(math.nan, OWN)
    check = DepartureCheck(islands, 100.0)
    check.step(50.0)
    with pytest.raises(TimeWentBackwards):
        check.step(49.0)


def test_unknown_configuration_and_route(islands) -> None:
    with pytest.raises(EngineInputError, match="unknown configuration 'helicopter'"):
        AirborneEngine(islands, "helicopter")
    with pytest.raises(EngineInputError, match="unknown route"):
        DepartureCheck(islands, 0.0, ("route1", "route9"))


@pytest.mark.parametrize(
    "own",
    [
        OwnState(10.0, math.nan, 0.0, 304.8, 0.0, 78.0, 0.0, 0.0),
        OwnState(10.0, 0.0, 0.0, 304.8, math.inf, 78.0, 0.0, 0.0),
        OwnState(8.0, 0.0, 0.0, 304.8, 0.0, 78.0, 0.0, 0.0),  # stale: older than own_state_max_age_s
        OwnState(11.0, 0.0, 0.0, 304.8, 0.0, 78.0, 0.0, 0.0),  # from the future
    ],
    ids=["nan-position", "inf-velocity", "stale", "future"],
)
def test_no_valid_own_state_is_degraded_never_clear(engine, own) -> None:
    r = engine.step(10.0, own, batch([1]))
    assert r.health == "degraded" and not r.clear
    assert [a.level for a in r.alerts] == [AlertLevel.DEGRADED]
    r = engine.step(10.1, OwnState(10.1, 0.0, 0.0, 304.8, 0.0, 78.0, 0.0, 0.0))
    assert r.health == "ok" and [a.level for a in r.alerts] == [AlertLevel.INFO]


def test_degraded_alert_once_while_it_lasts(engine) -> None:
    alerts = []
    for k in range(5):
        t = 10.0 + 0.1 * k
        alerts += engine.step(t, OwnState(t, math.nan, 0.0, 304.8, 0.0, 78.0, 0.0, 0.0)).alerts
    assert len(alerts) == 1
    assert engine.step(11.0, OwnState(11.0, 0, 0, 304.8, 0, 78.0, 0, 0)).counters["degraded_steps"] == 5


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.integers(-5, 5),
            finite_or_not,
            finite_or_not,
            finite_or_not,
            finite_or_not,
            finite_or_not,
            finite_or_not,
            st.integers(-3, 9),
        ),
        max_size=30,
    )
)
def test_garbage_batches_never_crash_and_every_update_is_accounted_for(islands, rows) -> None:
    engine = AirborneEngine(islands, "multicopter")
    ids = [r[0] for r in rows]
    b = TrackBatch.of(
        ids,
        [10.0 - abs(r[1]) % 5 if math.isfinite(r[1]) else r[1] for r in rows],
        [r[2] for r in rows],
        [r[3] for r in rows],
        304.8,
        [r[4] for r in rows],
        [r[5] for r in rows],
        [r[6] for r in rows],
        [r[7] for r in rows],
    )
    r = engine.step(10.0, OWN, b)
    dropped = sum(v for k, v in r.counters.items() if k not in ("expired", "degraded_steps"))
    assert dropped + engine.tracks.size == len(rows)
    assert np.isfinite(engine.tracks.pos).all()


def test_unknown_scenario_key_is_a_clear_error(islands, tmp_path: Path) -> None:
    p = tmp_path / "s.toml"
    p.write_text('[scenario]\nname = "x"\nkind = "airborne"\nroute = "route1"\nspeedup = 3\n')
    with pytest.raises(ConfigError, match=r"s.toml: scenario.speedup: unknown key"):
        load_scenario(p, islands)
    p.write_text('[scenario]\nname = "x"\nkind = "airborne"\nroute = "route7"\n')
    with pytest.raises(ConfigError, match=r"scenario.route: unknown value 'route7'"):
        load_scenario(p, islands)


def test_fractional_class_code_is_the_adapters_bug() -> None:
    with pytest.raises(EngineInputError, match="whole numbers"):
        TrackBatch.of([1], 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.5)


def test_a_ready_field_matrix_of_the_wrong_shape_is_refused() -> None:
    with pytest.raises(EngineInputError, match=r"fields must be \(8, 2\)"):
        TrackBatch.of_fields(np.array([1, 2]), np.zeros((8, 3)), 0.0)
    b = TrackBatch.of_fields(np.array([1, 2]), np.zeros((8, 2)), 0.0)
    assert not b.fields.flags.writeable and not b.track_id.flags.writeable  # the engine may keep views
