"""Every encounter script in scenarios/encounters/ flown as a user runs it: MAVSDK 4 on the vehicle's
API link, the daemon beside it, against the built-in SITL and against ArduCopter and PX4 where
``../shared`` has them. The script's exit code is the verdict; a flight without the daemon must fail
it (the criteria can fail): on the built-in SITL (the baselines on the real stacks are the QuadPlane's,
in tests/test_real_stacks.py: one flight without the daemon is enough to show the criteria bite)."""

from __future__ import annotations

import ast
import contextlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.daemon_harness import daemon_args, free_udp_port, process
from tests.real_stacks import SPEEDUP, require_stack
from tests.test_real_stacks import SCENARIO_5, SCENARIO_7, actions, assert_avoided
from uamcas_mav.runner.stack import fly_on_stack

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted(p for p in (ROOT / "scenarios/encounters").glob("*.py") if not p.name.startswith("_"))
pytestmark = pytest.mark.encounter
#: the built-in SITL's clock for the scripts. At 40x a loaded CI run saw the daemon react late (the
#: descent too shallow: CPA 703 m / 67 m, inside warning, then the diversion to V3)
SITL_SPEEDUP = 25


def scenario_of(script: Path) -> Path:
    """The scenario the script's docstring and SCENARIO name: what feeds its intruders."""
    for node in ast.parse(script.read_text()).body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "SCENARIO":
            return ROOT / ast.literal_eval(node.value)
    raise AssertionError(f"{script.name} names no SCENARIO")


def fly_on_sitl(script: Path, tmp_path: Path, *, cas: bool, timeout_s: float = 240.0) -> subprocess.CompletedProcess:
    api, daemon = free_udp_port(), free_udp_port()
    sitl = ["sitl", "--scenario", str(scenario_of(script)), "--config", "multicopter", "--api",
            f"udpout:127.0.0.1:{api}", "--cas", f"udpout:127.0.0.1:{daemon}", "--no-link", "gcs",
            "--speedup", str(SITL_SPEEDUP), "--duration", "4000"]  # fmt: skip
    cmd = [sys.executable, str(script), "--connect", f"udpin://127.0.0.1:{api}", "--timeout", str(timeout_s)]
    with contextlib.ExitStack() as stack:
        if cas:
            stack.enter_context(process(daemon_args(daemon, "multicopter", tmp_path / "logs"), tmp_path / "daemon.log"))
        stack.enter_context(process(sitl, tmp_path / "sitl.log"))
        return subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)


@pytest.mark.slow(wall_s=60)
@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_encounter_script_passes_on_the_builtin_sitl(script, tmp_path) -> None:
    r = fly_on_sitl(script, tmp_path, cas=True)
    verdict = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else r.stderr[-2000:]
    assert r.returncode == 0 and verdict.startswith("PASS "), verdict


@pytest.mark.slow(wall_s=45)
def test_without_the_daemon_the_headon_script_fails(tmp_path) -> None:
    # 40 s at 25x: past the CPA (718 s of sim time), short of the landing
    r = fly_on_sitl(ROOT / "scenarios/encounters/headon_drone.py", tmp_path, cas=False, timeout_s=40.0)
    verdict = r.stdout.strip().splitlines()[-1]
    assert r.returncode == 1 and verdict.startswith("FAIL head-on drone:"), verdict
    assert "NOT DescendAndHover NOT announced" in verdict and "inside warning" in verdict, verdict


def pilot(script: Path, *more: str) -> list[str]:
    return [sys.executable, str(script), "--connect", "{connect}", "--timeout", "900", *more]


@pytest.mark.realstack(wall_s=190)
@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_encounter_script_passes_on_arducopter(script, islands, tmp_path) -> None:
    """The script is the ground station that starts the flight; the daemon acquires it. The head-on
    flight is signed: the key set with SETUP_SIGNING on SERIAL0 (ArduPilot's channel 0, where the
    unsigned script still talks), the daemon requiring signatures on SERIAL2, the emitter signing."""
    require_stack("ardupilot")
    signed = scenario_of(script).name == SCENARIO_5.name
    key = tmp_path / "vehicle.key"
    key.write_text("uamcas signed ArduCopter flight\n")
    # the head-on flight ends at the resume (CI time): the landing at V2 on ArduCopter is row 7's
    r = fly_on_stack(islands, scenario_of(script), "multicopter", "ardupilot", gcs_start=True,
                     pilot=pilot(script, *(["--until-resumed"] if signed else [])),
                     speedup=SPEEDUP["ardupilot"], workdir=tmp_path, signing_key=key if signed else None)  # fmt: skip
    assert r["pilot_rc"] == 0 and r["pilot_verdict"].startswith("PASS "), r["pilot_verdict"]
    assert "flight acquired" in actions(r) and "DepartOnRoute" not in " ".join(actions(r))
    signing = json.loads((tmp_path / "daemon" / "stats.json").read_text())["signing"].get("master", {})
    if signed:
        assert "landing at V2 not judged" in r["pilot_verdict"], r["pilot_verdict"]
        assert_avoided(r, ["AUTO", "GUIDED", "AUTO"], "DescendAndHover", landed=None)
        # every frame the daemon took was signed with the key and verified
        assert signing["signed"] > 1000 and signing.get("bad_signature", 0) == 0, signing
        assert signing.get("unsigned", 0) == 0, signing  # ArduCopter signs everything once it has a key
    if scenario_of(script).name == SCENARIO_7.name:
        # the offset path is a guided target moved ahead as the vehicle flies (re-sent DO_REPOSITION)
        assert_avoided(r, ["AUTO", "GUIDED", "AUTO"], "ParallelOffset 2000 m right")
        assert r["cpa_horizontal_m"] > 900.0  # beside the drone on the offset path (the warning radius is 830 m)


@pytest.mark.realstack(wall_s=300)
@pytest.mark.xdist_group("px4")  # the PX4 flights one after the other: PX4 starved of CPU times its protocols out
@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_encounter_script_judges_px4_flown_by_the_daemon(script, islands, tmp_path) -> None:
    """PX4: the daemon departs by itself (its mission upload, arming and start in PX4's convention),
    avoids in OFFBOARD and resumes in MISSION; the script on PX4's GCS link only watches and judges.
    The flight ends at the resume (at 5x its second half is four minutes of CI time; the head-on
    flight to the end, landing at V2, was judged PASS in session 8: docs/stacks.md)."""
    require_stack("px4")
    watch = pilot(script, "--watch", "--until-resumed")
    r = fly_on_stack(islands, scenario_of(script), "multicopter", "px4", pilot=watch, speedup=SPEEDUP["px4"],
                     workdir=tmp_path)  # fmt: skip
    assert r["pilot_rc"] == 0 and r["pilot_verdict"].startswith("PASS "), r["pilot_verdict"]
    assert "landing at V2 not judged" in r["pilot_verdict"], r["pilot_verdict"]
    assert any(a.startswith("DepartOnRoute route1") for a in actions(r))
    if scenario_of(script).name == SCENARIO_5.name:
        assert_avoided(r, ["MISSION", "OFFBOARD", "MISSION"], "DescendAndHover", landed=None)
    if scenario_of(script).name == SCENARIO_7.name:  # the offset path: an OFFBOARD setpoint moved ahead
        assert_avoided(r, ["MISSION", "OFFBOARD", "MISSION"], "ParallelOffset 2000 m right", landed=None)
