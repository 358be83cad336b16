"""The daemon flying real flight stacks: ArduCopter, ArduPlane QuadPlane and PX4 SITL binaries
(``../shared``), the daemon a separate process over TCP / UDP, the intruders from ``uamcas emit`` into
the stack's ADS-B input — the whole of SPEC scenario 5 from take-off at V1 to touch-down.

Each test is one flight of several sim minutes at the stack's own speed-up; they run in parallel
(pytest-xdist), each stack on a free instance. Mode names are the stacks' own (pymavlink's tables).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.real_stacks import SPEEDUP, require_stack, subsequence
from uamcas_mav.runner.stack import fly_on_stack

ROOT = Path(__file__).resolve().parent.parent
SCENARIO_5 = ROOT / "scenarios/airborne/05_drone_headon_predictable.toml"
SCENARIO_7 = ROOT / "scenarios/airborne/07_drone_same_direction_predictable.toml"
pytestmark = pytest.mark.realstack


def actions(result) -> list[str]:
    return [e["action"] for e in result["events"]]


def assert_avoided(result, sequence: list[str], manoeuvre: str, landed: str | None = "V2") -> None:
    """``landed=None``: a flight stopped once resumed (the script's ``--until-resumed``): no landing yet."""
    acts = actions(result)
    assert subsequence(sequence, result["modes"]), result["modes"]
    executed = [e["action"] for e in result["events"] if e.get("status") == "executed"]
    assert any(a.startswith(manoeuvre) for a in executed) and "ResumeRoute" in executed, executed
    assert not any(e.get("status") == "failed" for e in result["events"]), [e for e in result["events"]
                                                                             if e.get("status") == "failed"]
    assert "phase tactical -> emergency" not in acts  # the tactical manoeuvre alone was enough
    assert not result["collision"] and not result["warning_entered"], (result["cpa_m"], result["cpa_vertical_m"])
    assert result["destination"] == landed


# A ground station starting the flight on ArduCopter, the daemon acquiring it: the encounter scripts are
# that ground station (MAVSDK 4), in tests/test_encounters.py; so is row 7's parallel offset on ArduCopter.


# Signed ArduCopter: the head-on script's flight in tests/test_encounters.py is signed (the key set with
# SETUP_SIGNING on SERIAL0, the daemon requiring signatures on SERIAL2, the emitter signing on SERIAL1).
# The daemon's own departure on ArduPilot: the QuadPlane flights below; on PX4, tests/test_encounters.py.


# PX4 (daemon departs, avoids, resumes; and its baseline without CAS): flown with the head-on encounter
# script on PX4's GCS link, in tests/test_encounters.py.


@pytest.mark.realstack(wall_s=45)
def test_without_cas_the_drone_hits_the_quadplane(islands, tmp_path) -> None:
    """The baseline: a ground station starts the route, nobody avoids; flown until the encounter is over.
    (PX4's baseline is the encounter script's flight without the daemon, tests/test_encounters.py; on
    ArduCopter the same geometry is the multicopter's CPA 86 m vertical only because the daemon descends.)"""
    require_stack("quadplane")
    r = fly_on_stack(islands, SCENARIO_5, "tilt_rotor", "quadplane", cas=False, until_passed=True,
                     speedup=SPEEDUP["quadplane"], workdir=tmp_path)  # fmt: skip
    assert r["events"] == [] and r["cpa_m"] is not None
    assert r["collision"], (r["cpa_m"], r["cpa_horizontal_m"], r["cpa_vertical_m"])


#: the QuadPlane's turn at a slower clock: its margin is thin, and a loaded machine's late reaction at
#: 20x ate it once (CPA 1,377 m against the 1,380 m warning radius, in a full CI run)
TURN_SPEEDUP = 12.0


@pytest.mark.realstack(wall_s=110)
def test_quadplane_turns_right_and_resumes_with_traffic_from_both_inputs(islands, tmp_path) -> None:
    """Tilt-rotor on ArduPlane's QuadPlane (Q_GUIDED_MODE 1). The SITL QuadPlane cruises at 34 m/s, not the
    tilt-rotor's 67.1 m/s, so the 45 deg turn clears the 1,380 m warning envelope by about 15-25 m only
    (docs/stacks.md); tracks come both forwarded by ArduPilot and straight from the emitter, one track."""
    require_stack("quadplane")
    r = fly_on_stack(islands, SCENARIO_5, "tilt_rotor", "quadplane", traffic="both", speedup=TURN_SPEEDUP,
                     workdir=tmp_path)  # fmt: skip
    assert_avoided(r, ["AUTO", "GUIDED", "AUTO"], "TurnTo")
    turn = next(e for e in r["events"] if e["action"].startswith("TurnTo"))
    assert "(right)" in turn["action"]
    stats = (tmp_path / "daemon" / "stats.json").read_text()
    assert '"from_autopilot"' in stats and '"from_traffic"' in stats
    assert any(a.startswith("vehicle limit") for a in actions(r))  # 34 m/s vs 67.1 assumed: said, not found out


@pytest.mark.realstack(wall_s=65)
def test_quadplane_diverts_to_v3_and_lands_there_in_qland(islands, tmp_path) -> None:
    """Scenario 5 with the drone appearing only 45 s before the meeting: inside the caution envelope at
    once, the turn cannot clear the warning envelope, the emergency turn follows and the flight diverts
    to the nearest vertiport (V3 at L1), landing in QLAND."""
    require_stack("quadplane")
    late = tmp_path / "late_drone.toml"
    late.write_text(SCENARIO_5.read_text().replace("lead_s = 300.0", "lead_s = 45.0"))
    r = fly_on_stack(islands, late, "tilt_rotor", "quadplane", speedup=SPEEDUP["quadplane"], workdir=tmp_path / "f")
    acts = actions(r)
    assert "phase tactical -> emergency" in acts and any(a.startswith("DivertTo V3") for a in acts), acts
    assert subsequence(["AUTO", "GUIDED", "QLAND"], r["modes"]), r["modes"]
    assert r["destination"] == "V3" and not r["collision"]
