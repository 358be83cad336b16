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

from uamcas_mav.errors import UamcasError
from uamcas_mav.mavlink.endpoint import parse_endpoint
from uamcas_mav.mavlink.route_mission import RouteItem, item_message

M = mavutil.mavlink
_log = logging.getLogger("uamcas.gcs")


class GcsError(UamcasError):
    """The autopilot refused or did not answer what the ground station asked."""


def connect(url: str, timeout_s: float = 30.0) -> Any:
    ep = parse_endpoint(url)
    spelled = f"{ep.kind}:{ep.host}:{ep.port}" if ep.kind in ("tcp", "udpin", "udpout") else str(ep)
    conn = mavutil.mavlink_connection(spelled, source_system=255, source_component=190, autoreconnect=True)
    hb = conn.wait_heartbeat(timeout=timeout_s)
    if hb is None:
        raise GcsError(f"{url}: no HEARTBEAT within {timeout_s:.0f} s")
    return conn


def set_params(conn: Any, params: dict[str, float], timeout_s: float = 20.0) -> None:
    """PARAM_SET each, until the autopilot echoes its PARAM_VALUE (re-sent every second)."""
    todo = dict(params)
    end = time.monotonic() + timeout_s
    while todo and time.monotonic() < end:
        for name, value in todo.items():
            conn.mav.param_set_send(conn.target_system, conn.target_component, name.encode(), float(value),
                                    M.MAV_PARAM_TYPE_REAL32)  # fmt: skip
        until = time.monotonic() + 1.0
        while todo and time.monotonic() < until:
            msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
            if msg is not None and msg.param_id in todo and abs(msg.param_value - todo[msg.param_id]) < 1e-3:
                del todo[msg.param_id]
    if todo:
        raise GcsError(f"parameters not taken: {sorted(todo)}")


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
    params = [*p, 0, 0, 0, 0, 0, 0, 0][:7]
    conn.mav.command_long_send(conn.target_system, conn.target_component, cmd, 0, *params)
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if ack is not None and ack.command == cmd:
            return int(ack.result)
    return -1


def arm_and_start(conn: Any, timeout_s: float = 120.0) -> None:
    """Arm once the pre-arm checks pass (re-tried: an EKF settling answers DENIED), then MISSION_START."""
    end = time.monotonic() + timeout_s
    result = -1
    while time.monotonic() < end:
        result = _command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        if result == M.MAV_RESULT_ACCEPTED:
            break
        time.sleep(1.0)
    else:
        raise GcsError(f"arming refused (MAV_RESULT {result}) for {timeout_s:.0f} s")
    result = _command(conn, M.MAV_CMD_MISSION_START, 0)
    if result != M.MAV_RESULT_ACCEPTED:
        raise GcsError(f"MISSION_START refused (MAV_RESULT {result})")
    _log.info("mission started")


def fly_mission(url: str, items: list[RouteItem], params: dict[str, float] | None = None) -> None:
    conn = connect(url)
    try:
        if params:
            set_params(conn, params)
        upload(conn, items)
        arm_and_start(conn)
    finally:
        conn.close()
