"""The in-process flight of a shipped scenario (``uamcas decide``): closed loop, metrics from truth."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from sim_vehicles.placement import reference_track
from tests.conftest import CONFIGS
from uamcas_mav.cli import main
from uamcas_mav.runner.inprocess import fly
from uamcas_mav.scenario import load_scenario

pytestmark = pytest.mark.batch

ROOT = Path(__file__).resolve().parent.parent
SCENARIO_5 = ROOT / "scenarios/airborne/05_drone_headon_predictable.toml"


@pytest.fixture(scope="module")
def scenario5(islands):
    return load_scenario(SCENARIO_5, islands)


@pytest.mark.parametrize("config", CONFIGS)
def test_scenario5_cas_keeps_the_drone_out_of_the_warning_envelope(islands, scenario5, config) -> None:
    env = islands.configurations[config].envelope
    on = fly(islands, scenario5, config, cas=True)
    off = fly(islands, scenario5, config, cas=False)
    # Without CAS the drone on a collision course comes inside the collision envelope.
    assert off.collision and off.cpa_horizontal_m < env.collision_m
    # With CAS: the configuration's head-on manoeuvre, and a CPA outside the warning envelope.
    expected = "DescendAndHover" if config in ("multicopter", "lift_cruise") else "TurnTo"
    actions = [e.action for e in on.events if e.phase == "tactical" and not e.action.startswith(("phase", "alert"))]
    assert actions and actions[0].startswith(expected)
    assert not on.collision
    assert on.cpa_horizontal_m > env.warning_m or on.cpa_vertical_m > env.warning_half_height_m
    assert "emergency" not in {e.phase for e in on.events}
    assert on.destination == "V2" and on.ground_delay_s == 0.0
    assert on.air_delay_s is not None and on.air_delay_s > 0  # avoiding costs time
    assert on.total_delay_s == pytest.approx(on.air_delay_s)


def test_reference_flight_matches_the_table1_method(islands) -> None:
    """Simulated T_S vs the paper's t = d / v per phase; the difference is the acceleration,
    deceleration and turns, which Table 1 ignores."""
    geo = islands.geography
    for config, route_name in [(c, r) for c in CONFIGS for r in ("route1", "route2")]:
        c = islands.configurations[config]
        route = geo.routes[route_name]
        dest_z = geo.vertiports["V2"].elevation_amsl_m - geo.frame.origin_alt_amsl_m
        theory = (
            geo.cruise_altitude_m / c.climb_m_s
            + route.length_m / c.cruise_m_s
            + (geo.cruise_altitude_m - dest_z) / c.descent_m_s
        )
        flown, _ = reference_track(islands, route_name, config)
        # Accelerating to and from cruise costs v / (2 a) each way; the approach flies 90 % of the
        # deceleration limit, and fly-by turns cut corners.
        slack = c.cruise_m_s / (2 * c.accel_m_s2) + c.cruise_m_s / (2 * c.decel_m_s2)
        assert theory <= flown <= theory + slack + 5.0, (config, route_name, theory, flown)


def test_same_scenario_and_seed_give_the_same_result(islands, scenario5) -> None:
    a = fly(islands, scenario5, "tilt_rotor", seed=3)
    b = fly(islands, scenario5, "tilt_rotor", seed=3)
    assert a == b


def test_decide_cli_prints_the_sequence_and_writes_json(tmp_path, capsys) -> None:
    out = tmp_path / "r.json"
    assert main(["decide", str(SCENARIO_5), "--config", "vectored_thrust", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "phase clear -> tactical" in text and "TurnTo" in text and "CPA" in text
    data = json.loads(out.read_text())
    assert data["configuration"] == "vectored_thrust" and data["cas"] is True
    assert data["collision"] is False and data["cpa_m"] > 1545.0


def test_decide_cli_reports_a_bad_scenario_cleanly(tmp_path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[scenario]\nname = "x"\nkind = "airborne"\nroute = "route1"\ncolour = 1\n')
    proc = subprocess.run(
        [sys.executable, "-m", "uamcas_mav", "decide", str(bad)], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 2
    assert "scenario.colour: unknown key" in proc.stderr and "Traceback" not in proc.stderr


SHIPPED = sorted((ROOT / "scenarios").glob("*/*.toml"))


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_skipping_what_decides_nothing_changes_no_decision(islands, path) -> None:
    """The fast path (sensing windows in a quiet sky, steady stretches flown at once) against every step
    stepped: the same decisions, the same outcome. Positions differ by rounding only, which can move a
    later threshold crossing by a step or so (row 9, tilt-rotor: a diversion 0.1 s early, then 2 s)."""
    scenario = load_scenario(path, islands)
    refs: dict = {}
    flights = (("multicopter", True), ("vectored_thrust", True), ("lift_cruise", False), ("tilt_rotor", False))
    for config, cas in flights:
        fast = fly(islands, scenario, config, cas=cas, references=refs)
        slow = fly(islands, scenario, config, cas=cas, references=refs, coast=False)
        kinds = [[(e.phase, e.action.split()[0], e.track) for e in r.events] for r in (fast, slow)]
        assert kinds[0] == kinds[1], (config, cas)
        assert max((abs(a.t_s - b.t_s) for a, b in zip(fast.events, slow.events, strict=True)), default=0.0) <= 2.5
        assert (fast.collision, fast.warning_entered, fast.destination, fast.route) == (
            slow.collision, slow.warning_entered, slow.destination, slow.route)  # fmt: skip
        assert fast.cpa_m == pytest.approx(slow.cpa_m, abs=1.0)
        assert fast.flight_time_s == pytest.approx(slow.flight_time_s, abs=2.5)
        assert fast.counters == slow.counters, (config, cas)
