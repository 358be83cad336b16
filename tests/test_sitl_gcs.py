"""The SITL seen by a ground station (pymavlink as the GCS), over real UDP, SITL in its own process."""

from __future__ import annotations

import itertools
import math
import time

import pytest
from pymavlink import mavutil

from tests.sitl_process import free_udp_port, sitl_process

M = mavutil.mavlink

SCENARIO = """
[scenario]
name = "gcs_test"
kind = "ground"
route = "route1"

[[intruders]]
id = 1
class = "drone"
behaviour = "predictable"
position = [48.36, 11.79]
altitude_m = 120.0
speed_m_s = 10.0
course_deg = 90.0

[[intruders]]
id = 2
class = "bird"
behaviour = "predictable"
position = [48.35, 11.77]
altitude_m = 80.0
speed_m_s = 12.0
course_deg = 200.0
"""


def recv(gcs, kind: str, timeout: float = 5.0, cond=lambda m: True):
    end = time.time() + timeout
    while time.time() < end:
        m = gcs.recv_match(type=kind, blocking=True, timeout=max(0.05, end - time.time()))
        if m is not None and cond(m):
            return m
    raise AssertionError(f"no {kind} within {timeout} s")


def command(gcs, cmd: int, *params: float, target: int = 1) -> int:
    p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
    gcs.mav.command_long_send(target, 1, cmd, 0, *p)
    return recv(gcs, "COMMAND_ACK", cond=lambda a: a.command == cmd).result


@pytest.fixture(params=["multicopter", "tilt_rotor"])
def gcs(request, tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text(SCENARIO)
    port = free_udp_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    with sitl_process(
        "--scenario",
        str(scenario),
        "--config",
        request.param,
        "--gcs",
        f"udpout:127.0.0.1:{port}",
        "--no-link",
        "api",
        "--no-link",
        "cas",
        "--speedup",
        "5",
    ) as proc:
        conn.config = request.param
        # udpin learns where to send from the first packet it receives: wait for the vehicle first.
        recv(conn, "HEARTBEAT", timeout=20, cond=lambda m: m.get_srcComponent() == 1)
        yield conn
        assert proc.poll() is None, "the SITL died during the test"
    conn.close()


def test_heartbeat_type_and_mode_names(gcs, islands) -> None:
    hb = recv(gcs, "HEARTBEAT", cond=lambda m: m.get_srcComponent() == 1)
    assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.type == islands.configurations[gcs.config].mav_type
    on_ground = "LOITER" if gcs.config == "multicopter" else "QLOITER"
    assert mavutil.mode_string_v10(hb) == on_ground
    assert command(gcs, M.MAV_CMD_DO_SET_MODE, 1, 4 if gcs.config == "multicopter" else 15) == M.MAV_RESULT_ACCEPTED
    hb = recv(gcs, "HEARTBEAT", cond=lambda m: m.get_srcComponent() == 1 and mavutil.mode_string_v10(m) == "GUIDED")
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def test_every_command_is_acknowledged(gcs) -> None:
    guided = 4 if gcs.config == "multicopter" else 15
    assert command(gcs, M.MAV_CMD_DO_SET_MODE, 1, 99) == M.MAV_RESULT_DENIED  # no such mode
    assert command(gcs, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 50) == M.MAV_RESULT_DENIED  # not armed
    assert command(gcs, M.MAV_CMD_DO_SET_MODE, 1, guided) == M.MAV_RESULT_ACCEPTED
    assert command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert command(gcs, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 50) == M.MAV_RESULT_ACCEPTED
    assert command(gcs, M.MAV_CMD_DO_CHANGE_SPEED, 1, 10, -1) == M.MAV_RESULT_ACCEPTED
    assert command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_DENIED  # in the air
    assert command(gcs, M.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, 48.36, 11.79, 500) == M.MAV_RESULT_ACCEPTED
    assert command(gcs, M.MAV_CMD_NAV_LOITER_UNLIM) == M.MAV_RESULT_ACCEPTED
    assert command(gcs, M.MAV_CMD_DO_REPOSITION, -1, 0, 0, 0, math.nan, math.nan, 500) == M.MAV_RESULT_DENIED
    for unsupported in (M.MAV_CMD_DO_DIGICAM_CONTROL, M.MAV_CMD_PREFLIGHT_CALIBRATION, 31000, 60000):
        assert command(gcs, unsupported) == M.MAV_RESULT_UNSUPPORTED
    assert command(gcs, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
    v = recv(gcs, "AUTOPILOT_VERSION")
    assert v.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    # A command for another system is not ours to answer.
    gcs.mav.command_long_send(7, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0) is None


def test_adsb_vehicle_for_every_intruder_with_its_class(gcs) -> None:
    seen = {}
    end = time.time() + 5
    while len(seen) < 2 and time.time() < end:
        m = gcs.recv_match(type="ADSB_VEHICLE", blocking=True, timeout=1)
        if m is not None:
            seen[m.ICAO_address] = m
    assert set(seen) == {1, 2}
    assert seen[1].callsign == "DRN00001" and seen[1].emitter_type == M.ADSB_EMITTER_TYPE_UAV
    assert seen[2].callsign == "BRD00002"
    assert seen[1].get_srcSystem() == 1 and seen[1].get_srcComponent() == M.MAV_COMP_ID_ADSB
    assert abs(seen[1].lat * 1e-7 - 48.36) < 0.01 and seen[1].altitude == pytest.approx((448 + 120) * 1000, abs=2000)


def test_params_and_message_interval(gcs) -> None:
    gcs.mav.param_request_list_send(1, 1)
    first = recv(gcs, "PARAM_VALUE")
    values = {first.param_id: first.param_value}
    while len(values) < first.param_count:
        m = recv(gcs, "PARAM_VALUE")
        values[m.param_id] = m.param_value
    assert values["SYSID_THISMAV"] == 1.0
    gcs.mav.param_set_send(1, 1, b"RTL_ALT", 12000.0, M.MAV_PARAM_TYPE_REAL32)
    assert recv(gcs, "PARAM_VALUE", cond=lambda m: m.param_id == "RTL_ALT").param_value == 12000.0
    # 2 Hz position: consecutive GLOBAL_POSITION_INT 500 ms apart in sim time.
    assert command(gcs, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 500_000) == 0
    stamps = []
    recv(gcs, "GLOBAL_POSITION_INT")
    time.sleep(0.5)
    while gcs.recv_match(type="GLOBAL_POSITION_INT", blocking=False) is not None:
        pass  # drop what was queued before the change took effect
    for _ in range(4):
        stamps.append(recv(gcs, "GLOBAL_POSITION_INT").time_boot_ms)
    gaps = {b - a for a, b in itertools.pairwise(stamps)}
    assert gaps == {500}


def test_guided_position_target_and_mission_set_current(gcs) -> None:
    guided = 4 if gcs.config == "multicopter" else 15
    assert command(gcs, M.MAV_CMD_DO_SET_MODE, 1, guided) == M.MAV_RESULT_ACCEPTED
    assert command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert command(gcs, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 40) == M.MAV_RESULT_ACCEPTED
    start = recv(gcs, "GLOBAL_POSITION_INT", timeout=20, cond=lambda m: m.relative_alt > 39_000)
    target_lat = start.lat + 30_000  # 0.003 deg, about 330 m north
    gcs.mav.set_position_target_global_int_send(
        0,
        1,
        1,
        M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        0b110111111000,
        target_lat,
        start.lon,
        40.0,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
    )
    # within 4 m of the target (1e-7 deg of latitude is 1.1 cm)
    there = recv(gcs, "GLOBAL_POSITION_INT", timeout=20, cond=lambda m: abs(m.lat - target_lat) < 400)
    assert abs(there.lon - start.lon) < 100 and there.relative_alt == pytest.approx(40_000, abs=500)
    # A three-item mission, then MISSION_SET_CURRENT.
    gcs.mav.mission_count_send(1, 1, 3, 0)
    for seq in range(3):
        assert recv(gcs, "MISSION_REQUEST_INT").seq == seq
        gcs.mav.mission_item_int_send(
            1,
            1,
            seq,
            M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            M.MAV_CMD_NAV_WAYPOINT,
            0,
            1,
            0,
            0,
            0,
            math.nan,
            start.lat + 1000 * seq,
            start.lon,
            40.0,
            0,
        )
    assert recv(gcs, "MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    gcs.mav.mission_set_current_send(1, 1, 2)
    assert recv(gcs, "MISSION_CURRENT", cond=lambda m: m.seq == 2).total == 2  # home (item 0) excluded, as ArduPilot
