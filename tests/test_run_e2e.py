"""End to end over MAVLink: ``uamcas run`` — the SITL and the CAS daemon as separate processes on free
UDP ports, in lockstep — for every configuration, with and without UAM-CAS (SPEC scenario 5)."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from tests.conftest import CONFIGS
from uamcas_mav.runner.decide import render
from uamcas_mav.runner.run import fly

pytestmark = pytest.mark.batch

SCENARIO_5 = Path(__file__).resolve().parent.parent / "scenarios/airborne/05_drone_headon_predictable.toml"


def executed(result: dict) -> list[str]:
    """The manoeuvres the autopilot accepted (the daemon reports those, not its requests)."""
    return [e["action"] for e in result["events"] if e.get("status") == "executed" and e["phase"] != "ground"]


def inside_warning(result: dict, env) -> bool:
    return result["cpa_horizontal_m"] <= env.warning_m and result["cpa_vertical_m"] <= env.warning_half_height_m


@pytest.mark.parametrize("config", CONFIGS)
def test_scenario5_over_mavlink(islands, tmp_path, config) -> None:
    env = islands.configurations[config].envelope
    on = fly(islands, SCENARIO_5, config, cas=True, workdir=tmp_path / "cas")
    actions = [e["action"] for e in on["events"]]
    expected = "DescendAndHover" if config in ("multicopter", "lift_cruise") else "TurnTo"
    manoeuvres = executed(on)
    assert manoeuvres[0].startswith(expected), actions
    assert manoeuvres[-1] == "ResumeRoute"
    assert on["route"] == "route1" and on["ground_delay_s"] == 0.0 and on["destination"] == "V2"
    assert not on["collision"] and not inside_warning(on, env)
    assert on["air_delay_s"] > 0
    text = render(on, "scenario 5")  # what `uamcas demo` prints
    assert "mode mavlink" in text and "landed at V2" in text and "collision envelope entered: no" in text
    off = fly(islands, SCENARIO_5, config, cas=False, workdir=tmp_path / "nocas")
    assert off["collision"] and inside_warning(off, env)
    assert off["destination"] == "V2" and abs(off["air_delay_s"]) < 2.0  # the reference flight, over MAVLink


def test_the_same_run_repeats_exactly(islands, tmp_path) -> None:
    """Lockstep over real UDP with separate processes: the same scenario and seed, the same result."""
    a = fly(islands, SCENARIO_5, "vectored_thrust", workdir=tmp_path / "a")
    b = fly(islands, SCENARIO_5, "vectored_thrust", workdir=tmp_path / "b")
    assert a == b
    assert (tmp_path / "a/truth.jsonl").read_text() == (tmp_path / "b/truth.jsonl").read_text()


def test_busy_waiting_flies_the_same_flight(islands, tmp_path) -> None:
    """``--busy-wait`` changes how the pair waits for each other, never what they compute."""
    a = fly(islands, SCENARIO_5, "vectored_thrust", workdir=tmp_path / "a")
    b = fly(islands, SCENARIO_5, "vectored_thrust", workdir=tmp_path / "b", busy_wait=True)
    assert a == b
    assert (tmp_path / "a/truth.jsonl").read_text() == (tmp_path / "b/truth.jsonl").read_text()
    log = (tmp_path / "b/sitl.log").read_text()
    if len(os.sched_getaffinity(0)) > 1:
        assert re.search(r"lockstep pair on processor\(s\) \(\d+, \d+\), busy-waiting", log), log[-2000:]
        assert "(lockstep, busy-waiting 5 ms after each datagram)" in (tmp_path / "b/daemon.log").read_text()
    else:
        assert "--busy-wait needs two processors" in log


SCENARIO_1 = SCENARIO_5.parent / "01_drone_right_predictable.toml"
SCENARIO_9 = SCENARIO_5.parent / "09_bird_headon_predictable.toml"
GROUND_1 = SCENARIO_5.parent.parent / "ground/02_overhead_hold_300s.toml"


@pytest.mark.parametrize("config", CONFIGS)
def test_scenario1_hovers_for_the_drone_from_the_right(islands, tmp_path, config) -> None:
    r = fly(islands, SCENARIO_1, config, workdir=tmp_path)
    done = executed(r)
    assert done == ["Hover", "ResumeRoute"], done
    assert not r["collision"] and r["destination"] == "V2"
    # Vectored thrust brakes from 78 m/s for about 40 s: the drone has nearly crossed when it stops.
    assert r["hover_time_s"] > (2.0 if config == "vectored_thrust" else 10.0)
    assert r["air_delay_s"] > r["hover_time_s"]  # hovering costs at least its own duration


def test_ground_hold_then_departure(islands, tmp_path) -> None:
    r = fly(islands, GROUND_1, "vectored_thrust", workdir=tmp_path)
    ground = [e for e in r["events"] if e["phase"] == "ground" and e["action"] != "mission start"]
    assert ground[0]["action"].startswith("HoldOnGround"), ground
    assert ground[-1]["action"].startswith("DepartOnRoute route1") and ground[-1]["t_s"] == pytest.approx(360.0, abs=1)
    assert r["ground_delay_s"] == 300.0 and r["route"] == "route1" and r["destination"] == "V2"
    start = next(e for e in r["events"] if e["action"] == "mission start")
    assert start["status"] == "executed" and start["t_s"] >= ground[-1]["t_s"]  # armed and started: ACKed
    assert abs(r["air_delay_s"]) < 2.0 and r["total_delay_s"] == pytest.approx(300.0, abs=2.0)


@pytest.mark.parametrize("config", ["tilt_rotor", "vectored_thrust"])
def test_emergency_diversion_lands_at_the_nearest_vertiport(islands, tmp_path, config) -> None:
    r = fly(islands, SCENARIO_9, config, workdir=tmp_path)
    done = executed(r)
    phases = [e["phase"] for e in r["events"]]
    assert "emergency" in phases and "diverting" in phases
    assert "DivertTo V3" in done and done[-1] == "land at V3", done
    assert r["destination"] == "V3" and not r["collision"]
