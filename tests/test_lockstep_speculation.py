"""The lockstep SITL's speculation: a step taken ahead while the daemon works, kept only where the
daemon's answer could not have changed it, undone otherwise. The flight must be the same frame for
frame, whether every speculative step stands, some are undone (the encounter's commands), or all are
undone (``speculation="undo"``: every handshake puts a checkpoint back and replays what happened since,
up to ``CHECKPOINT_EVERY`` handshakes of it, so state the snapshot misses or the replay gets wrong
shows)."""

from __future__ import annotations

import io
import pickle
import re
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sim_vehicles.sensor import DetectionSensor
from sim_vehicles.sitl import Sitl, SitlStats
from sim_vehicles.snapshot import Snapshot
from uamcas_mav.mavlink.endpoint import parse_endpoint
from uamcas_mav.runner.run import fly
from uamcas_mav.scenario import load_scenario

AIRBORNE = Path(__file__).resolve().parent.parent / "scenarios/airborne"


def _sitl(islands, name: str) -> Sitl:
    scenario = load_scenario(AIRBORNE / name, islands)
    return Sitl(islands, scenario, "multicopter", links={"cas": parse_endpoint("udpout:127.0.0.1:9")},
                lockstep_peers=("cas",), speedup=float("inf"))  # fmt: skip


def _state(sitl: Sitl) -> bytes:
    """Everything the snapshot covers, as bytes (configuration and pymavlink objects by reference)."""
    shared = {id(x): n for n, x in enumerate((sitl.islands, sitl.ap_codec.mav, sitl.sensor_codec.mav))}

    class Pickler(pickle.Pickler):
        def persistent_id(self, obj: object) -> int | None:
            return shared.get(id(obj))

    out = io.BytesIO()
    Pickler(out, protocol=5).dump((sitl.autopilot, sitl.intruders, sitl.sensor, sitl.stats, sitl.rng))
    return out.getvalue()


def _twice_undone(state, snap_of, two_steps) -> None:
    """Taken, two steps, restored: the state as it was; the same two steps again: the same state."""
    before = state()
    snap = snap_of()
    first = two_steps()
    after = state()
    assert after != before
    snap.restore()
    assert state() == before
    assert repr(two_steps()) == repr(first)
    assert state() == after


@pytest.mark.parametrize("name", ["05_drone_headon_predictable.toml", "09_bird_headon_predictable.toml"])
def test_snapshot_puts_the_sky_back(islands, name) -> None:
    """The intruders in the sky (arrays moved in place, birds reacting) and a noisy, lossy sensor drawing
    from the generator it shares with them."""
    sitl = _sitl(islands, name)
    intruders = sitl.intruders
    sensor = DetectionSensor(replace(sitl.sensor.model, position_sigma_m=5.0, velocity_sigma_m_s=0.5,
                                     dropout_p=0.2), sitl.rng)  # fmt: skip
    t, dt = float(intruders.appear_s.max()) + 1.0, 0.05
    own = np.array(intruders.pos.mean(axis=0))  # among them: every one within the sensor's range

    def state() -> bytes:
        return pickle.dumps((intruders, sensor, sitl.rng.bit_generator.state))

    def two_steps() -> list:
        out = []
        for _ in range(2):
            intruders.step(t, dt, own, np.zeros(3))
            out.append(sensor.sweep(t + dt, intruders, own))
        return out

    for _ in range(40):
        _twice_undone(state, lambda: Snapshot(intruders, sensor), two_steps)
        two_steps()
        t += 2 * dt


def test_snapshot_puts_the_vehicle_back(islands) -> None:
    """The autopilot flying a GUIDED take-off: vehicle, autopilot, mission store and the SITL's counters."""
    sitl = _sitl(islands, "05_drone_headon_predictable.toml")
    ap = sitl.autopilot
    assert ap._arm(True, False)[0] == ap._set_mode(ap.modes.guided)[0] == ap._takeoff(300.0)[0] == 0
    roots = (ap, sitl.intruders, sitl.sensor, sitl.stats)

    def two_steps() -> tuple:
        sitl.step()
        sitl.step()
        return sitl.tick, ap.vehicle.s

    def snap() -> _Undo:
        tick = sitl.tick  # the SITL's own counter, as the lockstep's undo puts it back
        return _Undo(Snapshot(*roots), lambda: setattr(sitl, "tick", tick))

    for k in range(600):
        if k % 60 == 0:
            _twice_undone(lambda: _state(sitl), snap, two_steps)
        sitl.step()
    assert ap.vehicle.s.z_m > 50.0  # it flew


class _Undo:
    def __init__(self, snap: Snapshot, then) -> None:
        self.snap, self.then = snap, then

    def restore(self) -> None:
        self.snap.restore()
        self.then()


def test_snapshot_refuses_a_container_it_cannot_copy() -> None:
    stats = SitlStats()
    stats.extra = defaultdict(int)  # type: ignore[attr-defined]
    with pytest.raises(TypeError, match="defaultdict"):
        Snapshot(stats)


def _frames(tlog: Path) -> list[bytes]:
    """The .tlog's frames without their time stamps (8 bytes before each; MAVLink 2, signed or not),
    read here: ``mavutil.mavlink_connection(..., dialect=...)`` would switch pymavlink's dialect for
    the whole test process."""
    data, at, out = tlog.read_bytes(), 0, []
    while at < len(data):
        f = at + 8
        assert data[f] == 0xFD, f"not a MAVLink 2 frame at byte {f}"
        end = f + 12 + data[f + 1] + (13 if data[f + 2] & 1 else 0)
        out.append(data[f:end])
        at = end
    return out


@pytest.mark.batch
def test_the_flight_is_the_same_with_speculation(islands, tmp_path) -> None:
    """Scenario 5 with UAM-CAS: off, on (the daemon's commands undo a few steps, each replayed from a
    checkpoint up to 16 handshakes old), every step undone."""
    runs = {s: fly(islands, AIRBORNE / "05_drone_headon_predictable.toml", "vectored_thrust",
                   workdir=tmp_path / s, speculation=s) for s in ("off", "on", "undo")}  # fmt: skip
    assert runs["on"] == runs["off"] == runs["undo"]
    files = ("truth.jsonl", "daemon/events.jsonl")
    for f in files:
        assert (tmp_path / "on" / f).read_bytes() == (tmp_path / "off" / f).read_bytes() == (
            tmp_path / "undo" / f).read_bytes(), f  # fmt: skip
    received = _frames(tmp_path / "off/daemon/session.tlog")  # every frame the daemon got, in order
    assert len(received) > 10_000
    assert _frames(tmp_path / "on/daemon/session.tlog") == received
    assert _frames(tmp_path / "undo/daemon/session.tlog") == received
    counts = {}
    for s in ("on", "undo"):
        found = re.search(r"speculative steps: (\d+) stood, (\d+) undone", (tmp_path / s / "sitl.log").read_text())
        assert found, s
        counts[s] = int(found[1]), int(found[2])
    stood, undone = counts["on"]
    assert stood > 1000 and 0 < undone < stood  # the commands and the mission upload undo a few
    assert counts["undo"][0] == 0 and counts["undo"][1] == stood + undone
    assert "speculative" not in (tmp_path / "off/sitl.log").read_text()
