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

import pytest
from pymavlink import mavutil

from tests.daemon_harness import SCENARIO_5, daemon_args, free_udp_port, process
from uamcas_mav.runner.processes import stop

MODULE = "uamcas_mav.integrations.mavproxy"
#: MAVProxy is slow Python: in loaded full CI runs (20x twice, 12x once) the alerts of the avoidance were
#: missing from its console and from its own .tlog — the datagram that carried them lost at a reader
#: that fell behind (never when run alone). Slower, and in CI (root) the two MAVProxies ahead of the
#: other workers' processes, as an operator's ground station is ahead of a machine's batch work.
SPEEDUP = 10.0
PRIORITY = -5


def mavproxy(port: int, workdir: Path, name: str, *extra: str) -> subprocess.Popen:
    """MAVProxy as a user starts it, with a console on stdin/stdout (answering typed commands)."""
    cmd = [str(Path(sys.executable).parent / "mavproxy.py"), "--master", f"udpin:127.0.0.1:{port}",
           "--logfile", str(workdir / f"{name}.tlog"), "--state-basedir", str(workdir / name), *extra]  # fmt: skip
    (workdir / name).mkdir()
    out = (workdir / f"{name}.out").open("w")
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    ahead = (lambda: os.setpriority(os.PRIO_PROCESS, 0, PRIORITY)) if os.geteuid() == 0 else None
    return subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=out, stderr=subprocess.STDOUT, text=True, env=env,
                            preexec_fn=ahead)  # fmt: skip


def fly_with_mavproxy(tmp_path: Path) -> tuple[str, str]:
    """Scenario 5 (the head-on drone) on the SITL at 10x with the daemon. On the GCS link, MAVProxy with
    the module (asked for its traffic every 2 s until the CAS has resumed the route), which forwards
    everything to a second, plain MAVProxy (``--out``). Both consoles, as text."""
    cas, gcs, plain_port = free_udp_port(), free_udp_port(), free_udp_port()
    out = tmp_path / "with.out"
    plain = mavproxy(plain_port, tmp_path, "plain", "--load-module", "adsb")
    gcs_proc = mavproxy(gcs, tmp_path, "with", "--load-module", f"{MODULE},adsb",
                        "--out", f"udpout:127.0.0.1:{plain_port}")  # fmt: skip
    try:
        with process(daemon_args(cas, "multicopter", tmp_path / "logs", "--depart-at", "10"), tmp_path / "daemon.log"):
            sitl = ["sitl", "--scenario", str(SCENARIO_5), "--config", "multicopter",
                    "--cas", f"udpout:127.0.0.1:{cas}", "--gcs", f"udpout:127.0.0.1:{gcs}", "--no-link", "api",
                    "--speedup", str(SPEEDUP), "--duration", "3000"]  # fmt: skip
            with process(sitl, tmp_path / "sitl.log") as proc:
                deadline = time.monotonic() + 240.0
                while time.monotonic() < deadline and proc.poll() is None:
                    time.sleep(2.0)
                    assert gcs_proc.stdin is not None
                    gcs_proc.stdin.write("adsb status\ncas tracks\n")
                    gcs_proc.stdin.flush()
                    if re.search(r"Mode GUIDED.*Mode AUTO", out.read_text(), re.S):
                        time.sleep(2.0)  # the resume's alert too
                        break
    finally:
        stop(gcs_proc)  # SIGTERM, then SIGKILL after 10 s
        stop(plain)
    return out.read_text(), (tmp_path / "plain.out").read_text()


@pytest.mark.slow(wall_s=110)
def test_mavproxy_shows_vehicle_modes_intruders_and_cas_alerts(tmp_path) -> None:
    console, plain = fly_with_mavproxy(tmp_path)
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
    # Why the module exists: the plain MAVProxy got the same messages and prints none of the alerts
    # (its console shows STATUSTEXT of the autopilot, 1:1, only)
    assert "Mode GUIDED" in plain and "Detected vehicle 1:196" in plain, plain[-2000:]
    assert "UAM-CAS" not in plain
    tlog = mavutil.mavlink_connection(str(tmp_path / "plain.tlog"))  # what it received and logged
    texts = []
    while (m := tlog.recv_match(type="STATUSTEXT")) is not None:
        if m.get_srcComponent() == 196:
            texts.append(m.text)
    assert any(t.startswith("UAM-CAS CAUTION") for t in texts), texts
