"""The soak at CI size (issue 11; ``tests/soak.py``): the real daemon over UDP beside a real
mosquitto, 250 tracks coming and going and three encounters in 15 minutes of autopilot time at 10x.
``bench/bench_soak.py`` flies 1,000 tracks for 10 hours and draws the curves.

In the Docker lane: one after the other with the Docker test, whose image build fills the disk — a
daemon beside that still writes its events and outbox journal on its loop (docs/security.md, "The
soak"), and the soak would measure the disk, not a drift."""

from __future__ import annotations

import pytest

from tests.mqtt_broker import broker
from tests.soak import SoakPlan, findings, run_soak

PLAN = SoakPlan(hours=0.25, tracks=250, speedup=10.0, encounter_every_s=300.0, sample_every_s=30.0, warmup_s=300.0)


@pytest.mark.slow(wall_s=100)
@pytest.mark.xdist_group("docker")
def test_a_thousand_churning_tracks_leave_memory_counters_and_outbox_flat(tmp_path) -> None:
    with broker(tmp_path) as b:
        r = run_soak(PLAN, tmp_path, b.port, progress=False)
    assert findings(r) == [], f"see {tmp_path}/daemon.log"
    d, f = r.driver, r.final
    # the churn happened: more ids came and went than there are slots, each expired in the daemon
    assert d["tracks_retired"] > PLAN.tracks
    assert f["track_inputs"]["expired"] >= d["tracks_retired"] - 40
    # every encounter was avoided and every avoidance ended in a resume, but the last one's (still passing)
    assert d["encounters"] == 3
    assert d["guided"] >= 3 and d["auto"] >= 2
    assert r.mqtt["kinds"].get("manoeuvre", 0) >= 5
    # the operations centre got every QoS-1 event once, and the daemon's outbox had nothing left
    assert r.mqtt["n_missing"] == 0 and r.mqtt["duplicates"] == 0
    assert r.mqtt["last_seq"] == f["mqtt"]["delivered"]
    assert r.samples[-1]["status"]["counters"]["outbox_pending"] == 0
