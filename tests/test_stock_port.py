"""The built-in SITL's CAS link behaves as a stock ArduPilot telemetry port — checked side by side with
the real ArduCopter SITL (SERIAL2), the same client code against both:

- nothing but HEARTBEAT (and a few one-off messages) until the companion asks; EXTENDED_SYS_STATE and
  ADSB_VEHICLE only on request;
- SET_MESSAGE_INTERVAL is ACKed and starts the stream; REQUEST_DATA_STREAM (no ACK) starts its group;
- missions follow ArduPilot's convention: item 0 comes back as the home position (frame GLOBAL,
  altitude AMSL) whatever was uploaded there, and MISSION_CURRENT's total leaves it out.
"""

from __future__ import annotations

import contextlib
import hashlib
import time
from collections.abc import Iterator

import pytest
from pymavlink import mavutil

from tests.real_stacks import require_stack
from tests.sitl_process import free_udp_port, sitl_process
from uamcas_mav.mavlink.route_mission import item_message, route_mission, stack_mission
from uamcas_mav.mavlink.signing import timestamp_of
from uamcas_mav.peers.gcs import setup_signing
from uamcas_mav.runner.stacks import start_stack

M = mavutil.mavlink
STREAMED = {"GLOBAL_POSITION_INT", "ATTITUDE", "EXTENDED_SYS_STATE", "ADSB_VEHICLE", "VFR_HUD", "MISSION_CURRENT"}


@contextlib.contextmanager
def companion_port(kind: str, islands, tmp_path, key: bytes | None = None) -> Iterator[object]:
    """A pymavlink connection where a companion computer sits: the SITL's CAS link or ArduCopter's SERIAL2.
    With ``key``: the vehicle signs (the SITL's --signing-key --require-signing; ArduCopter's SETUP_SIGNING
    on SERIAL0, after which its other ports take signed frames only)."""
    if kind == "builtin":
        port = free_udp_port()
        signed = []
        if key is not None:
            (kf := tmp_path / "vehicle.key").write_text(key.hex())
            signed = ["--signing-key", str(kf), "--require-signing"]
        with sitl_process("--config", "multicopter", "--cas", f"udpout:127.0.0.1:{port}", "--no-link", "gcs",
                          "--no-link", "api", "--speedup", "10", *signed):  # fmt: skip
            conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=196)
            try:
                yield conn
            finally:
                conn.close()
        return
    require_stack("ardupilot")
    sp = start_stack("ardupilot", islands, "multicopter", speedup=10, workdir=tmp_path)
    try:
        if key is not None:
            setup_signing(sp.gcs_url, key)
        conn = mavutil.mavlink_connection(sp.daemon_url, source_system=1, source_component=196)
        try:
            yield conn
        finally:
            conn.close()
    finally:
        sp.stop()


def collect(conn, seconds: float) -> dict[str, int]:
    seen: dict[str, int] = {}
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        m = conn.recv_match(blocking=True, timeout=0.1)
        if m is not None and m.get_srcComponent() == 1:
            seen[m.get_type()] = seen.get(m.get_type(), 0) + 1
    return seen


def wait_msg(conn, kind: str, timeout: float = 5.0, cond=lambda m: True):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = conn.recv_match(type=kind, blocking=True, timeout=0.2)
        if m is not None and cond(m):
            return m
    raise AssertionError(f"no {kind} within {timeout} s")


def ack(conn, cmd: int, *p: float) -> int:
    conn.mav.command_long_send(1, 1, cmd, 0, *[*p, 0, 0, 0, 0, 0, 0, 0][:7])
    return wait_msg(conn, "COMMAND_ACK", cond=lambda a: a.command == cmd).result


@pytest.mark.parametrize("kind", ["builtin", "arducopter"])
def test_companion_port_streams_only_what_is_asked_for(kind, islands, tmp_path) -> None:
    with companion_port(kind, islands, tmp_path) as conn:
        assert conn.wait_heartbeat(timeout=30) is not None
        unasked = collect(conn, 2.0)
        assert unasked.get("HEARTBEAT", 0) >= 1
        assert not STREAMED & set(unasked), unasked
        assert ack(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 200_000) == 0
        assert ack(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1_000_000) == 0
        wait_msg(conn, "GLOBAL_POSITION_INT")
        assert wait_msg(conn, "EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_ON_GROUND
        conn.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_EXTRA1, 4, 1)  # the older protocol: no ACK
        wait_msg(conn, "ATTITUDE")
        assert "VFR_HUD" not in collect(conn, 1.0)  # EXTRA2 was not asked for


def wait_home(conn, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        conn.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
        m = conn.recv_match(type="HOME_POSITION", blocking=True, timeout=1.0)
        if m is not None and m.latitude != 0:
            return
    raise AssertionError(f"no home position within {timeout} s")


@pytest.mark.parametrize("kind", ["builtin", "arducopter"])
def test_mission_item_zero_is_home(kind, islands, tmp_path) -> None:
    items = stack_mission(route_mission(islands.geography, "route1"), "ardupilot")
    v1 = islands.geography.vertiports["V1"]
    with companion_port(kind, islands, tmp_path) as conn:
        assert conn.wait_heartbeat(timeout=30) is not None
        wait_home(conn)  # ArduPilot has no home (item 0 reads 0, 0, 0) until its EKF has a GPS origin
        refusals = []
        conn.mav.mission_count_send(1, 1, len(items), 0)
        while True:
            m = wait_msg(conn, ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"])
            if m.get_type() == "MISSION_ACK" and m.type == M.MAV_MISSION_NO_SPACE and len(refusals) < 10:
                refusals.append(m.type)  # ArduPilot right after boot: its mission storage is not up yet
                time.sleep(1.0)
                conn.mav.mission_count_send(1, 1, len(items), 0)
                continue
            if m.get_type() == "MISSION_ACK":
                assert m.type == M.MAV_MISSION_ACCEPTED, refusals
                break
            conn.mav.send(item_message(conn.mav, m.seq, items[m.seq]))
        conn.mav.mission_request_list_send(1, 1, 0)
        assert wait_msg(conn, "MISSION_COUNT").count == len(items)
        got = []
        for seq in range(len(items)):
            conn.mav.mission_request_int_send(1, 1, seq, 0)
            got.append(wait_msg(conn, "MISSION_ITEM_INT", cond=lambda m, s=seq: m.seq == s))
        conn.mav.mission_ack_send(1, 1, M.MAV_MISSION_ACCEPTED, 0)
        home = got[0]
        assert home.frame == M.MAV_FRAME_GLOBAL and home.z == pytest.approx(v1.elevation_amsl_m, abs=1.0)
        assert (home.x * 1e-7, home.y * 1e-7) == pytest.approx((v1.lat_deg, v1.lon_deg), abs=1e-5)
        assert [m.command for m in got[1:]] == [i.command for i in items[1:]]
        assert ack(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_MISSION_CURRENT, 500_000) == 0
        assert wait_msg(conn, "MISSION_CURRENT").total == len(items) - 1  # home left out


@pytest.mark.parametrize("kind", ["builtin", "arducopter"])
def test_a_signing_vehicle_answers_signed_commands_only(kind, islands, tmp_path) -> None:
    """Once the vehicle has a key, an unsigned COMMAND_LONG on the companion port gets no answer, the
    same command signed with the key is ACKed: ArduCopter (SETUP_SIGNING) and the built-in SITL alike."""
    key = hashlib.sha256(b"stock port signing").digest()
    with companion_port(kind, islands, tmp_path, key) as conn:

        def acks(n: int = 4) -> int:
            got = 0
            for _ in range(n):
                conn.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_GPS_RAW_INT,
                                           0, 0, 0, 0, 0, 0)  # fmt: skip
                got += conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0) is not None
            return got

        assert conn.wait_heartbeat(timeout=15) is not None  # the vehicle's, signed: taken (no key here yet)
        assert acks() == 0
        conn.setup_signing(key, sign_outgoing=True, initial_timestamp=timestamp_of(time.time()))
        assert acks() == 4
