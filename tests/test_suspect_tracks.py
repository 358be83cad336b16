"""Suspect tracks (core, sans-IO): a track born inside the warning envelope of a sensor that would have
seen it closing, or one of a burst of new ids, alerts at once but drives a manoeuvre only once it has
been reported, plausibly, for ``suspect_confirm_s``; one that stops or jumps is never confirmed."""

from __future__ import annotations

import math

import pytest

from tests.test_multi_track import V, Z, own
from uamcas_mav.core.airborne import AirborneEngine
from uamcas_mav.core.inputs import TrackBatch
from uamcas_mav.core.outputs import AlertLevel
from uamcas_mav.core.phases import Phase

#: vectored thrust's warning radius is 1,545 m: this drone, 1.3 km away and closing, is inside it
INSIDE = (1200.0, 500.0)


def drone(ids, t, xs, ys, z=Z) -> TrackBatch:
    """Drones at (x, y) relative to the ownship's position at ``t`` (flying north at V), closing west."""
    return TrackBatch.of(ids, t, xs, [y + V * t for y in ys], z, 10.0, 1.5 * math.pi, 0.0, 1)


def fly(engine: AirborneEngine, until_s: float, tracks_at) -> list:
    """10 Hz steps; ``tracks_at(t)`` gives the batch at t (or None)."""
    out = []
    for k in range(int(until_s * 10) + 1):
        t = k / 10
        out.append(engine.step(t, own(t), tracks_at(t)))
    return out


def first_emergency(results) -> float | None:
    return next((r.t_s for r in results if r.phase is Phase.EMERGENCY), None)


def born_inside(t: float) -> TrackBatch | None:
    """Track 1 appears at t = 1 s inside the warning envelope and is reported every step after."""
    return drone([1], t, [INSIDE[0] - 10.0 * (t - 1.0)], [INSIDE[1]]) if t >= 1.0 - 1e-9 else None


def test_a_track_born_inside_warning_alerts_at_once_and_drives_only_once_confirmed(islands) -> None:
    confirm = islands.intruders.tracking.suspect_confirm_s
    engine = AirborneEngine(islands, "vectored_thrust", sensor_range_m=6000.0)
    results = fly(engine, 5.0, born_inside)
    born = [a for r in results for a in r.alerts if "born inside the warning envelope" in a.reason]
    assert len(born) == 1 and born[0].t_s == pytest.approx(1.0) and born[0].level is AlertLevel.WARNING
    assert "the sensor sees 6000 m" in born[0].reason and born[0].track_id == 1
    assert not [m for r in results if r.t_s < 1.0 + confirm - 1e-9 for m in r.manoeuvres]
    assert first_emergency(results) == pytest.approx(1.0 + confirm)  # the first report at the confirmation time
    confirmed = [a for r in results for a in r.alerts if "confirmed" in a.reason]
    assert len(confirmed) == 1 and confirmed[0].t_s == pytest.approx(1.0 + confirm)
    drops = results[-1].counters
    assert drops["suspect_inside_warning"] == 1 and drops["suspect_confirmed"] == 1

    # Without a stated sensor range the gate is off: the emergency starts at the first report.
    plain = fly(AirborneEngine(islands, "vectored_thrust"), 5.0, born_inside)
    assert first_emergency(plain) == pytest.approx(1.0)
    assert not [a for r in plain for a in r.alerts if "suspect" in a.reason]


@pytest.mark.parametrize("after", ["silent", "jumping"])
def test_a_suspect_that_stops_or_jumps_is_never_confirmed(islands, after) -> None:
    def tracks(t: float) -> TrackBatch | None:
        if t < 1.0 - 1e-9:
            return None
        if t < 1.35 or after == "jumping":
            far = 20_000.0 if t >= 1.35 else 0.0  # then 20 km off at every report: dropped as jumps
            return drone([1], t, [INSIDE[0] + far], [INSIDE[1]])
        return None

    results = fly(AirborneEngine(islands, "vectored_thrust", sensor_range_m=6000.0), 8.0, tracks)
    assert first_emergency(results) is None and not [m for r in results for m in r.manoeuvres]
    drops = results[-1].counters
    assert drops["suspect_inside_warning"] == 1 and drops["suspect_confirmed"] == 0
    if after == "jumping":
        assert drops["jump"] > 20
    else:
        assert drops["expired"] == 1


@pytest.mark.parametrize("n", [20, 25])
def test_a_burst_of_new_ids_is_suspect_beyond_the_limit(islands, n) -> None:
    """n new ids at once, one of them inside the warning envelope (no sensor range: only the burst gate)."""
    limit = islands.intruders.tracking.burst_new_tracks
    ids = list(range(1, n + 1))
    xs = [INSIDE[0]] + [9000.0 + 100.0 * i for i in ids[1:]]
    ys = [INSIDE[1]] + [0.0] * (n - 1)
    engine = AirborneEngine(islands, "vectored_thrust")
    results = fly(engine, 4.0, lambda t: drone(ids, t, xs, ys) if t >= 1.0 else None)
    drops = results[-1].counters
    bursts = [a for r in results for a in r.alerts if "new tracks within" in a.reason]
    if n <= limit:
        assert drops["suspect_burst"] == 0 and not bursts
        assert first_emergency(results) == pytest.approx(1.0)
    else:
        assert drops["suspect_burst"] == n and len(bursts) == 1 and bursts[0].level is AlertLevel.CAUTION
        assert f"{n} new tracks within 1 s (more than {limit})" in bursts[0].reason
        confirm = islands.intruders.tracking.suspect_confirm_s
        assert first_emergency(results) == pytest.approx(1.0 + confirm)
        assert drops["suspect_confirmed"] == n
