"""MAVLink routing between the SITL's links: a GCS sees the CAS daemon's messages, and reaches it."""

from __future__ import annotations

from pymavlink import mavutil

from tests.sitl_process import free_udp_port, sitl_process
from tests.test_sitl_gcs import recv

M = mavutil.mavlink


def test_gcs_sees_cas_statustext_and_collision_and_reaches_the_cas() -> None:
    gp, cp = free_udp_port(), free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gp}", source_system=255, source_component=190)
    cas = mavutil.mavlink_connection(f"udpin:127.0.0.1:{cp}", source_system=1, source_component=196)
    with sitl_process(
        "--gcs", f"udpout:127.0.0.1:{gp}", "--cas", f"udpout:127.0.0.1:{cp}", "--no-link", "api", "--speedup", "5"
    ) as proc:
        recv(gcs, "HEARTBEAT", timeout=20, cond=lambda m: m.get_srcComponent() == 1)
        recv(cas, "HEARTBEAT", timeout=20, cond=lambda m: m.get_srcComponent() == 1)
        cas.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
        cas.mav.statustext_send(M.MAV_SEVERITY_WARNING, b"UAM-CAS: drone head-on, turning right")
        cas.mav.collision_send(
            M.MAV_COLLISION_SRC_ADSB,
            7,
            M.MAV_COLLISION_ACTION_REPORT,
            M.MAV_COLLISION_THREAT_LEVEL_HIGH,
            12.0,
            0.0,
            800.0,
        )
        text = recv(gcs, "STATUSTEXT", cond=lambda m: m.get_srcComponent() == 196)
        assert text.text.startswith("UAM-CAS") and text.get_srcSystem() == 1
        col = recv(gcs, "COLLISION", cond=lambda m: m.get_srcComponent() == 196)
        assert col.id == 7 and col.threat_level == M.MAV_COLLISION_THREAT_LEVEL_HIGH
        # A GCS command for the companion goes to the companion, not to the autopilot.
        gcs.mav.command_long_send(1, 196, M.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0)
        cmd = recv(cas, "COMMAND_LONG", cond=lambda m: m.target_component == 196)
        assert cmd.get_srcSystem() == 255
        assert gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0) is None  # the autopilot stayed out
        assert proc.poll() is None
    gcs.close()
    cas.close()
