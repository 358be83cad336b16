"""The ground station's wire: MAVLink 2 from its first frame, whatever it hears first and whatever ran
before it in the process (pymavlink's switch to MAVLink 2 is process-wide and set only by a MAVLink 2
frame heard first: a CI run's SETUP_SIGNING once failed on a MAVLink 1 connection)."""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys

from pymavlink.dialects.v10 import ardupilotmega as mavlink1
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from uamcas_mav.runner.processes import ROOT

# The station, in a process of its own without the switch: connect, then send SETUP_SIGNING (id 256).
STATION = """
import sys
from uamcas_mav.peers import gcs
conn = gcs.connect(sys.argv[1], timeout_s=10.0)
conn.mav.setup_signing_send(conn.target_system, conn.target_component, [7] * 32, 1)
conn.close()
"""


class _Out:
    """Where the MAVLink 1 encoder writes: nowhere (its frames are taken from the call)."""

    def write(self, buf: bytes) -> None:
        pass


def test_the_station_speaks_mavlink2_to_an_autopilot_heard_in_mavlink1() -> None:
    autopilot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    autopilot.bind(("127.0.0.1", 0))
    autopilot.settimeout(0.2)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        station_port = s.getsockname()[1]
    env = {k: v for k, v in os.environ.items() if k != "MAVLINK20"}
    proc = subprocess.Popen([sys.executable, "-c", STATION, f"udpin:127.0.0.1:{station_port}"], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
    v1 = mavlink1.MAVLink(_Out(), srcSystem=1, srcComponent=1)
    beat = mavlink1.MAVLink_heartbeat_message(mavlink1.MAV_TYPE_QUADROTOR, mavlink1.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                              0, 0, mavlink1.MAV_STATE_STANDBY, 3).pack(v1)  # fmt: skip
    assert beat[0] == mavlink1.PROTOCOL_MARKER_V1
    heard: list[bytes] = []
    try:
        while proc.poll() is None:
            autopilot.sendto(beat, ("127.0.0.1", station_port))
            with contextlib.suppress(TimeoutError):
                heard.append(autopilot.recv(300))
        output = proc.communicate(timeout=10)[0]
        while True:  # what it sent just before it ended is still queued here
            try:
                heard.append(autopilot.recv(300))
            except TimeoutError:
                break
    finally:
        if proc.poll() is None:
            proc.kill()
        autopilot.close()
    assert proc.returncode == 0, output
    parser = mavlink2.MAVLink(None)
    frames = [parser.decode(bytearray(f)) for f in heard]
    assert [m.get_msgId() for m in frames] == [mavlink2.MAVLINK_MSG_ID_SETUP_SIGNING]
    assert heard[0][0] == mavlink2.PROTOCOL_MARKER_V2 and frames[0].target_system == 1
