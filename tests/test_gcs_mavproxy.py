"""MAVProxy, the ground station ArduPilot users run, on the SITL + daemon as an operator runs it:
the vehicle, its modes through an avoidance, the intruders, the CAS alerts (docs/gcs.md), and no
false alarm. MAVProxy is a real process reading real UDP; its console is read from its stdout."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

from tests.daemon_harness import SCENARIO_5, daemon_args, free_udp_port, process

MODULE = "uamcas_mav.integrations.mavproxy"
SPEEDUP = 20.0


def mavproxy(gcs_port: int, workdir: Path, *modules: str) -> subprocess.Popen:
    """MAVProxy as a user starts it, with a console on stdin/stdout (answering typed commands)."""
    cmd = [str(Path(sys.executable).parent / "mavproxy.py"), "--master", f"udpin:127.0.0.1:{gcs_port}",
           "--logfile", str(workdir / "mav.tlog"), "--state-basedir", str(workdir)]  # fmt: skip
    if modules:
        cmd += ["--load-module", ",".join(modules)]
    out = (workdir / "mavproxy.out").open("w")
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=out, stderr=subprocess.STDOUT, text=True, env=env)


def fly_with_mavproxy(tmp_path: Path, *modules: str) -> str:
    """Scenario 5 (the head-on drone) on the SITL at 20x with the daemon; MAVProxy on the GCS link is
    asked for its traffic every 2 s until the CAS has resumed the route. Its console, as text."""
    cas, gcs = free_udp_port(), free_udp_port()
    out = tmp_path / "mavproxy.out"
    gcs_proc = mavproxy(gcs, tmp_path, *modules)
    try:
        with process(daemon_args(cas, "multicopter", tmp_path / "logs", "--depart-at", "10"), tmp_path / "daemon.log"):
            sitl = ["sitl", "--scenario", str(SCENARIO_5), "--config", "multicopter",
                    "--cas", f"udpout:127.0.0.1:{cas}", "--gcs", f"udpout:127.0.0.1:{gcs}", "--no-link", "api",
                    "--speedup", str(SPEEDUP), "--duration", "3000"]  # fmt: skip
            with process(sitl, tmp_path / "sitl.log") as proc:
                end = time.monotonic() + 150.0
                while time.monotonic() < end and proc.poll() is None:
                    time.sleep(2.0)
                    assert gcs_proc.stdin is not None
                    gcs_proc.stdin.write("adsb status\n" + ("cas tracks\n" if modules != ("adsb",) else ""))
                    gcs_proc.stdin.flush()
                    if re.search(r"Mode GUIDED.*Mode AUTO", out.read_text(), re.S):
                        time.sleep(2.0)  # the resume's alert too
                        break
    finally:
        gcs_proc.terminate()
        try:
            gcs_proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            gcs_proc.kill()
            gcs_proc.wait()
    return out.read_text()


def test_mavproxy_shows_vehicle_modes_intruders_and_cas_alerts(tmp_path) -> None:
    console = fly_with_mavproxy(tmp_path, MODULE, "adsb")
    assert "Detected vehicle 1:1" in console and "Detected vehicle 1:196" in console, console[-3000:]
    modes = re.findall(r"Mode (\w+)", console)
    assert modes[:4] == ["LOITER", "AUTO", "GUIDED", "AUTO"], modes  # take-off, avoidance, resume
    assert "fence breach" not in console  # the SITL's SYS_STATUS says the geofence is healthy
    # the alerts, a long one whole from its MAVLink 2 chunks (more than 50 characters)
    assert "CAS 1:196: UAM-CAS CAUTION: drone head-on" in console
    assert "CAS 1:196: UAM-CAS: DescendAndHover to 218.8 m above V1 (666.8 m AMSL)\n" in console
    assert "CAS 1:196: UAM-CAS: ResumeRoute" in console
    assert re.search(r"CAS 1:196: COLLISION track 1: threat low, action move horizontally", console)
    assert "FAILED" not in console
    # the intruder: MAVProxy's own adsb module counts it; `cas tracks` lists it with its distance
    assert "total threat count: 1" in console
    assert re.search(r"track 1 DRN00001 emitter \d+ \d+ m away", console), console[-3000:]


def test_without_the_module_mavproxy_shows_no_companion_alert(tmp_path) -> None:
    """Why the module exists: MAVProxy's console prints STATUSTEXT of the autopilot (1:1) only."""
    console = fly_with_mavproxy(tmp_path, "adsb")
    assert "Mode GUIDED" in console and "Detected vehicle 1:196" in console
    assert "UAM-CAS" not in console
