"""Simulator parts in process: CSV trajectories, bird reactions, the sensor model, mission protocol."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_vehicles.intruders import BIRD_CODE, PREDICTABLE, IntruderSet, IntruderSpec
from sim_vehicles.placement import intruder_specs
from sim_vehicles.sensor import DetectionSensor, SensorModel
from sim_vehicles.trajectory import load_trajectory
from uamcas_mav.errors import ConfigError
from uamcas_mav.scenario import load_scenario


def test_csv_trajectory_is_interpolated(islands, tmp_path) -> None:
    f = islands.geography.frame
    csv = tmp_path / "bird.csv"
    csv.write_text("t_s,lat_deg,lon_deg,alt_m\n10,48.36,11.79,100\n20,48.37,11.79,120\n")
    traj = load_trajectory(csv, f)
    p0, _ = traj.at(10.0)
    mid, vel = traj.at(15.0)
    p1, _ = traj.at(20.0)
    assert np.allclose(mid, (p0 + p1) / 2)
    assert vel[2] == pytest.approx(2.0) and vel[1] == pytest.approx((p1[1] - p0[1]) / 10.0)
    late, _ = traj.at(25.0)
    assert np.allclose(late, p1 + vel * 5.0)  # after the last row it keeps its last velocity


def test_csv_trajectory_in_a_scenario(islands, tmp_path) -> None:
    (tmp_path / "t.csv").write_text("t_s,lat_deg,lon_deg,alt_m\n0,48.36,11.79,100\n100,48.37,11.79,100\n")
    (tmp_path / "s.toml").write_text(
        '[scenario]\nname = "csv"\nkind = "ground"\nroute = "route1"\n'
        '[[intruders]]\nid = 3\nclass = "drone"\nbehaviour = "predictable"\n'
        'trajectory = "t.csv"\ntime_offset_s = 5.0\n'
    )
    scenario = load_scenario(tmp_path / "s.toml", islands)
    intruders = IntruderSet(intruder_specs(islands, scenario, "multicopter", 0.0), islands.intruders, 1670.0)
    assert not intruders.active(4.0).any() and intruders.active(5.0).all()
    for k in range(500):
        intruders.step(k * 0.1, 0.1, np.zeros(3), np.zeros(3))
    lat, _, _ = islands.geography.frame.to_geodetic(*intruders.pos[0])
    assert float(lat) == pytest.approx(48.36 + 0.01 * 45 / 100, abs=1e-6)  # t = 50 s is 45 s into the file


@pytest.mark.parametrize(
    ("header", "key"), [("t_s,lat_deg,lon_deg\n", "alt_m"), ("t_s,lat_deg,lon_deg,alt_m,hue\n", "hue")]
)
def test_bad_csv_trajectory(islands, tmp_path, header, key) -> None:
    csv = tmp_path / "x.csv"
    csv.write_text(header + "0,48.3,11.7,100\n1,48.3,11.7,100\n")
    with pytest.raises(ConfigError) as info:
        load_trajectory(csv, islands.geography.frame)
    assert info.value.key == key


def test_bird_reactions_follow_the_seed_and_the_shares(islands) -> None:
    def reactions(seed: int, n: int = 2000) -> np.ndarray:
        specs = [IntruderSpec(i, BIRD_CODE, PREDICTABLE, 0.0, (100.0, 0.0, 0.0), (0.0, 0.0, 0.0)) for i in range(n)]
        birds = IntruderSet(specs, islands.intruders, 1670.0, rng=np.random.default_rng(seed))
        birds.step(0.0, 0.1, np.zeros(3), np.zeros(3))
        return birds.vel[:, 2]

    a, b = reactions(1), reactions(1)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, reactions(2))
    dive, climb = (a < 0).mean(), (a > 0).mean()
    assert dive == pytest.approx(0.27, abs=0.03) and climb == pytest.approx(0.17, abs=0.03)


def test_sensor_latency_dropouts_and_range(islands) -> None:
    specs = [IntruderSpec(i + 1, 1, PREDICTABLE, 0.0, (1000.0 * (i + 1), 0.0, 0.0), (10.0, 0.0, 0.0)) for i in range(8)]
    intruders = IntruderSet(specs, islands.intruders, 1670.0)
    sensor = DetectionSensor(SensorModel(range_m=5500.0, latency_s=0.3, dropout_p=0.25), np.random.default_rng(0))
    arrivals = []
    for k in range(200):
        t = k * 0.1
        arrivals.append((t, sensor.sweep(t, intruders, np.zeros(3))))
        intruders.step(t, 0.1, np.zeros(3), np.zeros(3))
    for t, batch in arrivals:
        if len(batch):
            assert np.allclose(batch.t_s, t - 0.3)  # observed 0.3 s before it arrives
            assert batch.track_id.max() <= 5  # 6 km and beyond: out of range
    n = sum(len(b) for _, b in arrivals)
    expected = 5 * 197  # five in range, 197 sweeps delivered within the run
    assert n + sensor.dropped == pytest.approx(expected, abs=5)
    assert sensor.dropped / expected == pytest.approx(0.25, abs=0.05)
    assert math.isfinite(float(arrivals[-1][1].x_m.sum()))


def test_sensor_reports_follow_a_changing_velocity(islands) -> None:
    """The sensor keeps speed, course and climb between sweeps while no velocity changes: a pursuer's
    turns, a bird's reaction and a late placement must still show in the very next report."""
    from sim_vehicles.intruders import UNPREDICTABLE

    specs = [
        IntruderSpec(1, 1, UNPREDICTABLE, 0.0, (800.0, 0.0, 0.0), (0.0, 15.0, 0.0)),  # pursues at once
        IntruderSpec(2, BIRD_CODE, PREDICTABLE, 0.0, (0.0, 300.0, 0.0), (-10.0, 0.0, 0.0)),  # reacts
        IntruderSpec(3, 1, PREDICTABLE, math.inf, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),  # placed later
    ]
    s = IntruderSet(specs, islands.intruders, 1670.0, rng=np.random.default_rng(4))
    sensor = DetectionSensor(SensorModel(), np.random.default_rng(0))
    own = np.zeros(3)
    for k in range(60):
        t = k * 0.1
        if k == 30:
            s.place(2, t, np.array([-500.0, 0.0, 10.0]), np.array([3.0, 4.0, 1.0]))
        b = sensor.sweep(t, s, own)
        seen = s.active(t)
        assert np.array_equal(b.track_id, s.track_id[seen])
        vel = s.vel[seen]
        assert np.allclose(b.speed_m_s, np.hypot(vel[:, 0], vel[:, 1]), rtol=0, atol=1e-12)
        assert np.allclose(np.sin(b.course_rad) * b.speed_m_s, vel[:, 0], atol=1e-9)
        assert np.allclose(b.fields[6], vel[:, 2], rtol=0, atol=0)
        assert np.allclose(b.x_m, s.pos[seen, 0], rtol=0, atol=0)
        s.step(t, 0.1, own, np.zeros(3))
    assert s.pursuing[0] and s.vel_version > 0
