"""Every encounter script in scenarios/encounters/ flown as a user runs it: MAVSDK 4 on the vehicle's
API link, the daemon beside it, against the built-in SITL and against ArduCopter where
``../shared/ardupilot`` has it. The script's exit code is the verdict; a flight without the daemon
must fail it (the criteria can fail)."""

from __future__ import annotations

import ast
import contextlib
import subprocess
import sys
from pathlib import Path

import pytest

from tests.daemon_harness import daemon_args, free_udp_port, process
from tests.real_stacks import SPEEDUP, require_stack
from tests.test_real_stacks import SCENARIO_5, actions, assert_avoided
from uamcas_mav.tools.run_stack import fly_on_stack

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted(p for p in (ROOT / "scenarios/encounters").glob("*.py") if not p.name.startswith("_"))
pytestmark = pytest.mark.encounter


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
            "--speedup", "20", "--duration", "4000"]  # fmt: skip
    cmd = [sys.executable, str(script), "--connect", f"udpin://127.0.0.1:{api}", "--timeout", str(timeout_s)]
    with contextlib.ExitStack() as stack:
        if cas:
            stack.enter_context(process(daemon_args(daemon, "multicopter", tmp_path / "logs"), tmp_path / "daemon.log"))
        stack.enter_context(process(sitl, tmp_path / "sitl.log"))
        return subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_encounter_script_passes_on_the_builtin_sitl(script, tmp_path) -> None:
    r = fly_on_sitl(script, tmp_path, cas=True)
    verdict = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else r.stderr[-2000:]
    assert r.returncode == 0 and verdict.startswith("PASS "), verdict


def test_without_the_daemon_the_headon_script_fails(tmp_path) -> None:
    # 45 s at 20x: past the CPA (718 s of sim time), short of the landing
    r = fly_on_sitl(ROOT / "scenarios/encounters/headon_drone.py", tmp_path, cas=False, timeout_s=45.0)
    verdict = r.stdout.strip().splitlines()[-1]
    assert r.returncode == 1 and verdict.startswith("FAIL head-on drone:"), verdict
    assert "NOT DescendAndHover NOT announced" in verdict and "inside warning" in verdict, verdict


@pytest.mark.realstack(wall_s=190)
@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_encounter_script_passes_on_arducopter(script, islands, tmp_path) -> None:
    require_stack("ardupilot")
    pilot = [sys.executable, str(script), "--connect", "{connect}", "--timeout", "600"]
    r = fly_on_stack(islands, scenario_of(script), "multicopter", "ardupilot", pilot=pilot,
                     speedup=SPEEDUP["ardupilot"], workdir=tmp_path)  # fmt: skip
    assert r["pilot_rc"] == 0 and r["pilot_verdict"].startswith("PASS "), r["pilot_verdict"]
    # the script was the ground station that started the flight: the daemon acquired it (tests/test_real_stacks.py)
    assert "flight acquired" in actions(r) and "DepartOnRoute" not in " ".join(actions(r))
    if scenario_of(script).name == SCENARIO_5.name:
        assert_avoided(r, ["AUTO", "GUIDED", "AUTO"], "DescendAndHover")
