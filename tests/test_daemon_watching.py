"""A daemon without a departure of its own, beside the built-in SITL (free-running, separate processes):
it says it is watching, a ground station (pymavlink, on the SITL's GCS link) uploads and starts the
route, the daemon acquires the flight at take-off and reads the mission; a new mission uploaded by
the GCS mid-flight is read again. The CAS link is a stock port: the daemon's own requests make it
stream, and stats.json says which streams are live."""

from __future__ import annotations

from pymavlink import mavutil

from tests.daemon_harness import UdpProxy, daemon_args, events, log_has, process, sitl_args, stats, wait_for
from tests.sitl_process import free_udp_port
from uamcas_mav.mavlink.route_mission import route_mission, stack_mission
from uamcas_mav.peers import gcs

M = mavutil.mavlink
CONFIG = "multicopter"


def test_watching_daemon_acquires_a_gcs_flight_and_follows_a_new_mission(islands, tmp_path) -> None:
    route = stack_mission(route_mission(islands.geography, "route1"), "ardupilot")
    shorter = [*route[:3], route[-1]]  # home, take-off, one waypoint, the landing at V2
    dport, gport = free_udp_port(), free_udp_port()
    proxy = UdpProxy(dport)
    logs = tmp_path / "daemon"
    try:
        with process(daemon_args(dport, CONFIG, logs), tmp_path / "daemon.log"):
            wait_for(lambda: log_has(tmp_path / "daemon.log", "listening on"), 30, "the daemon's socket")
            sitl = sitl_args(proxy.port, CONFIG, 10.0)
            i = sitl.index("gcs")
            del sitl[i - 1 : i + 1]  # this time with a ground station
            with process([*sitl, "--gcs", f"udpout:127.0.0.1:{gport}"], tmp_path / "sitl.log"):
                wait_for(lambda: log_has(tmp_path / "daemon.log", "watching"), 30, "the daemon watching")
                conn = gcs.connect(f"udpin:127.0.0.1:{gport}")
                try:
                    gcs.upload(conn, route)
                    gcs.arm_and_start(conn)
                    wait_for(lambda: log_has(tmp_path / "daemon.log", "flight acquired"), 60, "the acquisition")
                    wait_for(lambda: log_has(tmp_path / "daemon.log", f"mission read {len(route)} items"), 30,
                             "the mission read")  # fmt: skip
                    gcs.upload(conn, shorter)  # the GCS replaces the mission in flight
                    wait_for(lambda: log_has(tmp_path / "daemon.log", f"mission read {len(shorter)} items"), 30,
                             "the new mission read")  # fmt: skip
                finally:
                    conn.close()
    finally:
        proxy.close()
    acts = [e["action"] for e in events(logs)]
    assert acts.index("flight watching -> airborne") < acts.index("mission changed")
    assert "DepartOnRoute" not in " ".join(acts)  # it never started a flight of its own
    st = stats(logs)
    live = {name for name, s in st["streams"].items() if s["live"]}
    assert {"GLOBAL_POSITION_INT", "ATTITUDE", "EXTENDED_SYS_STATE", "MISSION_CURRENT", "SYS_STATUS"} <= live
    assert all(s["request"] == "requested" for s in st["streams"].values()), st["streams"]
    assert st["params"]["values"]["WPNAV_SPEED"] == 3060.0  # read from the (built-in) autopilot
    assert not any(a.startswith("vehicle limit") for a in acts)  # the SITL flies the configuration
