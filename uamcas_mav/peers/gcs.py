"""A minimal ground station on pymavlink (MAVProxy's library): what a user's GCS does before a flight —
set parameters, upload a mission, wait for the pre-arm checks, arm, start. Used by ``uamcas run
--stack`` for the flight without CAS and for a flight started by a GCS while the daemon watches.
Blocking, with a deadline on every wait; a refusal is an error that names what was refused.
"""

from __future__ import annotations

import logging
import time
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from uamcas_mav.errors import UamcasError
from uamcas_mav.mavlink.endpoint import parse_endpoint
from uamcas_mav.mavlink.route_mission import RouteItem, item_message
from uamcas_mav.mavlink.signing import Verifier, timestamp_of

M = mavutil.mavlink
_log = logging.getLogger("uamcas.gcs")


class GcsError(UamcasError):
    """The autopilot refused or did not answer what the ground station asked."""


def connect(url: str, timeout_s: float = 30.0) -> Any:
    ep = parse_endpoint(url)
    spelled = f"{ep.kind}:{ep.host}:{ep.port}" if ep.kind in ("tcp", "udpin", "udpout") else str(ep)
    conn = _speaking_mavlink2(
        mavutil.mavlink_connection(spelled, source_system=255, source_component=190, autoreconnect=True)
    )
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:  # the autopilot's, not any component's (PX4 has several)
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if hb is not None and hb.autopilot != M.MAV_AUTOPILOT_INVALID:
            conn.target_system, conn.target_component = hb.get_srcSystem(), hb.get_srcComponent()
            return conn
    conn.close()
    raise GcsError(f"{url}: no autopilot HEARTBEAT within {timeout_s:.0f} s")


def _speaking_mavlink2(conn: Any) -> Any:
    """A pymavlink connection speaks MAVLink 1 (and knows no message above id 255, SETUP_SIGNING among
    them) until the first frame it hears is a MAVLink 2 one — unless an earlier connection in the same
    process set the process-wide switch. What this station sends must not depend on what ran before it."""
    if conn.WIRE_PROTOCOL_VERSION != "2.0":
        mav = mavlink2.MAVLink(conn, srcSystem=conn.source_system, srcComponent=conn.source_component)
        mav.robust_parsing = conn.robust_parsing
        conn.mav, conn.WIRE_PROTOCOL_VERSION = mav, mavlink2.WIRE_PROTOCOL_VERSION
    conn.first_byte = False
    return conn


def set_params(conn: Any, params: dict[str, float], timeout_s: float = 20.0) -> None:
    """PARAM_SET one at a time, in order (a stack may clamp one parameter to another's value), each until
    the autopilot echoes it in a PARAM_VALUE (re-sent every second)."""
    end = time.monotonic() + timeout_s
    for name, value in params.items():
        while True:
            if time.monotonic() > end:
                raise GcsError(f"parameter {name} = {value} not taken within {timeout_s:.0f} s")
            conn.mav.param_set_send(conn.target_system, conn.target_component, name.encode(), float(value),
                                    M.MAV_PARAM_TYPE_REAL32)  # fmt: skip
            msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
            while msg is not None and msg.param_id != name:
                msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
            if msg is not None and abs(msg.param_value - value) < 1e-3 * max(1.0, abs(value)):
                break


def upload(conn: Any, items: list[RouteItem], timeout_s: float = 30.0) -> None:
    end = time.monotonic() + timeout_s
    conn.mav.mission_count_send(conn.target_system, conn.target_component, len(items), 0)
    while time.monotonic() < end:
        msg = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True, timeout=1)
        if msg is None:
            conn.mav.mission_count_send(conn.target_system, conn.target_component, len(items), 0)
            continue
        if msg.get_type() == "MISSION_ACK":
            if msg.type != M.MAV_MISSION_ACCEPTED:
                raise GcsError(f"mission refused: MAV_MISSION_RESULT {msg.type}")
            return
        if 0 <= msg.seq < len(items):
            conn.mav.send(item_message(conn.mav, msg.seq, items[msg.seq], (conn.target_system, conn.target_component)))
    raise GcsError("mission upload timed out")


def _command(conn: Any, cmd: int, *p: float, timeout_s: float = 3.0) -> int:
    """Send and wait for the ACK; the autopilot's STATUSTEXT meanwhile (its reasons) goes to the log."""
    params = [*p, 0, 0, 0, 0, 0, 0, 0][:7]
    conn.mav.command_long_send(conn.target_system, conn.target_component, cmd, 0, *params)
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        msg = conn.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=0.5)
        if msg is not None and msg.get_type() == "STATUSTEXT":
            _log.info("autopilot says: %s", msg.text)
        elif msg is not None and msg.command == cmd:
            return int(msg.result)
    return -1


def arm_and_start(conn: Any, timeout_s: float = 120.0) -> None:
    """Arm once the pre-arm checks pass (re-tried: an EKF still settling answers DENIED), then MISSION_START;
    a refused start arms and starts again (seen once on a loaded machine: FAILED right after arming)."""
    end = time.monotonic() + timeout_s
    arm = start = -1
    while time.monotonic() < end:
        arm = _command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        if arm != M.MAV_RESULT_ACCEPTED:
            time.sleep(1.0)
            continue
        start = _command(conn, M.MAV_CMD_MISSION_START, 0)
        if start == M.MAV_RESULT_ACCEPTED:
            _log.info("mission started")
            return
        _log.warning("MISSION_START answered MAV_RESULT %d: arming and starting again", start)
        time.sleep(1.0)
    raise GcsError(f"no mission start within {timeout_s:.0f} s (last ARM result {arm}, MISSION_START {start})")


def setup_signing(url: str, key: bytes, timeout_s: float = 20.0) -> None:
    """Give the autopilot a signing key (SETUP_SIGNING, as MAVProxy's ``signing setup``) over a link it
    trusts unsigned (ArduPilot: its channel 0, SERIAL0), and wait until what it sends is signed with
    that key — SETUP_SIGNING has no acknowledgement."""
    conn = connect(url)
    check = Verifier(key)
    try:
        end = time.monotonic() + timeout_s
        next_send = 0.0
        while time.monotonic() < end:
            if time.monotonic() >= next_send:
                conn.mav.setup_signing_send(conn.target_system, conn.target_component, list(key),
                                            timestamp_of(time.time()))  # fmt: skip
                next_send = time.monotonic() + 2.0
            msg = conn.recv_match(blocking=True, timeout=0.5)
            if msg is not None and msg.get_srcComponent() == conn.target_component:
                frame = bytes(msg.get_msgbuf())
                if frame[0] == M.PROTOCOL_MARKER_V2 and frame[2] & M.MAVLINK_IFLAG_SIGNED and check.accept(frame):
                    return
    finally:
        conn.close()
    raise GcsError(f"{url}: the autopilot does not sign with the key within {timeout_s:.0f} s (SETUP_SIGNING)")


def fly_mission(url: str, items: list[RouteItem], params: dict[str, float] | None = None) -> None:
    conn = connect(url)
    try:
        if params:
            set_params(conn, params)
        upload(conn, items)
        arm_and_start(conn)
    finally:
        conn.close()
