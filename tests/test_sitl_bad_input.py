"""Hostile and malformed input on a link: answered per protocol or dropped and counted; the SITL runs on."""

from __future__ import annotations

import ast
import math
import os
import re
import signal

import numpy as np
import pytest
from pymavlink import mavutil

from tests.sitl_process import free_udp_port, sitl_process
from tests.test_sitl_gcs import command, recv

M = mavutil.mavlink


def test_garbage_and_hostile_messages(tmp_path) -> None:
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    with sitl_process(
        "--config",
        "vectored_thrust",
        "--gcs",
        f"udpout:127.0.0.1:{port}",
        "--no-link",
        "api",
        "--no-link",
        "cas",
        "--speedup",
        "5",
    ) as proc:
        recv(gcs, "HEARTBEAT", timeout=20, cond=lambda m: m.get_srcComponent() == 1)
        rng = np.random.default_rng(7)
        for _ in range(50):  # random datagrams, some starting with a MAVLink 2 magic byte
            junk = bytes(rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8))
            gcs.write(junk if rng.random() < 0.5 else b"\xfd" + junk)
        frame = gcs.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(gcs.mav)
        gcs.write(frame[:7])  # truncated
        gcs.write(frame[:-1] + bytes([frame[-1] ^ 0xFF]))  # CRC broken
        # A mission of 0 items is accepted (it clears); of 10,000 refused for space.
        gcs.mav.mission_count_send(1, 1, 0, 0)
        assert recv(gcs, "MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
        gcs.mav.mission_count_send(1, 1, 10_000, 0)
        assert recv(gcs, "MISSION_ACK").type == M.MAV_MISSION_NO_SPACE
        # An item with a NaN position is refused with the parameter it is in.
        gcs.mav.mission_count_send(1, 1, 2, 0)
        assert recv(gcs, "MISSION_REQUEST_INT").seq == 0
        gcs.mav.mission_item_send(
            1, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, math.nan, 11.7, 300.0
        )
        assert recv(gcs, "MISSION_ACK").type == M.MAV_MISSION_INVALID_PARAM5_X
        # Guided targets with NaN altitude, commands with NaN coordinates, commands for someone else.
        gcs.mav.set_position_target_global_int_send(
            0,
            1,
            1,
            M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            0b110111111000,
            483600000,
            117900000,
            math.nan,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
        )
        assert command(gcs, M.MAV_CMD_DO_REPOSITION, -1, 0, 0, 0, math.nan, math.nan, math.nan) == M.MAV_RESULT_DENIED
        gcs.mav.command_long_send(42, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        # Still the same vehicle, still answering, still on time.
        assert command(gcs, M.MAV_CMD_DO_SET_MODE, 1, 15) == M.MAV_RESULT_ACCEPTED
        a = recv(gcs, "HEARTBEAT", cond=lambda m: m.get_srcComponent() == 1)
        b = recv(gcs, "HEARTBEAT", cond=lambda m: m.get_srcComponent() == 1)
        assert mavutil.mode_string_v10(b) == "GUIDED" and a.type == b.type
        assert proc.poll() is None
        os.kill(proc.pid, signal.SIGTERM)
        out, _ = proc.communicate(timeout=10)
    gcs.close()
    assert proc.returncode == 0
    errors = re.search(r"decode errors: (\{.*\})", out)
    assert errors, out
    counts = ast.literal_eval(errors.group(1))  # a dict printed by the SITL's own log line
    assert counts.get("bad_data", 0) + counts.get("truncated", 0) >= 30
    assert "'not_for_us': 1" in out  # the command for system 42
    assert "position_target_rejected" in out or "position_target_not_guided" in out
    assert "'invalid_item': 1" in out and "'too_many_items': 1" in out


@pytest.mark.parametrize("url", ["udpin://0.0.0.0:14540", "udpin:0.0.0.0:14540", "udp://:14540", "udpout:127.0.0.1:9"])
def test_endpoint_spellings(url) -> None:
    from uamcas_mav.mavlink.endpoint import parse_endpoint

    ep = parse_endpoint(url)
    assert ep.kind in ("udpin", "udpout") and ep.port in (14540, 9)


@pytest.mark.parametrize(
    "url", ["", "udpout://:14550", "http://x:1", "udpin:0.0.0.0:99999", "udpin:hostname:1", "tcp:127.0.0.1:port"]
)
def test_bad_endpoints_fail_clearly(url) -> None:
    from uamcas_mav.mavlink.endpoint import EndpointError, parse_endpoint

    with pytest.raises(EndpointError):
        parse_endpoint(url)
