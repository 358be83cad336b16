"""Lockstep over real UDP: the clock waits for the companion, and the same inputs give the same truth."""

from __future__ import annotations

import asyncio
import json

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_vehicles.lockstep import EchoCompanion
from tests.sitl_process import free_udp_port, sitl_process

pytestmark = pytest.mark.batch

M = mavlink


def scripted(reposition_at_s: float):
    """A companion that takes off in GUIDED at 1 s and repositions at ``reposition_at_s``."""
    sent: set[str] = set()

    def on_step(t: float, link) -> None:
        mav = link.codec.mav
        if t >= 1.0 and "takeoff" not in sent:
            sent.add("takeoff")
            link.send(mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0))
            link.send(mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
            link.send(mav.command_long_encode(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 60.0))
        if t >= reposition_at_s and "reposition" not in sent:
            sent.add("reposition")
            link.send(
                mav.command_int_encode(
                    1,
                    1,
                    M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                    M.MAV_CMD_DO_REPOSITION,
                    0,
                    0,
                    -1,
                    0,
                    0,
                    float("nan"),
                    483600000,
                    117900000,
                    60.0,
                )
            )

    return on_step


async def fly(tmp_path, name: str, reposition_at_s: float, scenario: str) -> tuple[list[dict], EchoCompanion]:
    port = free_udp_port()
    truth = tmp_path / f"{name}.jsonl"
    acks: list[int] = []
    async with EchoCompanion(
        f"udpin:127.0.0.1:{port}",
        on_step=scripted(reposition_at_s),
        on_message=lambda m: acks.append(m.result) if m.get_type() == "COMMAND_ACK" else None,
    ) as companion:
        with sitl_process(
            "--scenario",
            scenario,
            "--config",
            "multicopter",
            "--cas",
            f"udpout:127.0.0.1:{port}",
            "--no-link",
            "gcs",
            "--no-link",
            "api",
            "--lockstep",
            "--duration",
            "60",
            "--truth",
            str(truth),
        ) as proc:
            for _ in range(600):
                if proc.poll() is not None:
                    break
                await asyncio.sleep(0.1)
            assert proc.returncode == 0, proc.stdout.read() if proc.stdout else ""
    assert acks == [M.MAV_RESULT_ACCEPTED] * 4, acks
    return [json.loads(line) for line in truth.read_text().splitlines()], companion


@pytest.mark.asyncio
async def test_two_lockstep_runs_give_identical_truth(tmp_path) -> None:
    scenario = "scenarios/airborne/05_drone_headon_predictable.toml"
    a, comp_a = await fly(tmp_path, "a", 30.0, scenario)
    b, _ = await fly(tmp_path, "b", 30.0, scenario)
    c, _ = await fly(tmp_path, "c", 31.0, scenario)
    # consulted at every step that told it something: it asked for no stream, so the first step and
    # then the autopilot's 1 Hz HEARTBEAT, on the whole seconds
    assert comp_a.steps == 1 + 60
    assert len(a) == 600 and a[-1]["t_s"] == pytest.approx(60.0)
    assert a == b
    assert a[0]["own"][2] == 0.0 and max(s["own"][2] for s in a) == pytest.approx(60.0, abs=0.5)
    # The same flight with the reposition one second later is a different flight: the log can tell.
    assert a[:300] == c[:300] and a[300] != c[300]  # identical until t = 30 s, then apart


def test_lockstep_without_a_companion_runs_free(tmp_path) -> None:
    """No companion answers: after the timeout the run goes on, as fast as the CPU allows."""
    port = free_udp_port()
    truth = tmp_path / "t.jsonl"
    with sitl_process(
        "--cas",
        f"udpout:127.0.0.1:{port}",
        "--no-link",
        "gcs",
        "--no-link",
        "api",
        "--lockstep",
        "--lockstep-timeout",
        "0.5",
        "--duration",
        "300",
        "--truth",
        str(truth),
    ) as proc:
        out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0
    assert "dropped from the lockstep" in out
    assert len(truth.read_text().splitlines()) == 3000  # 300 s at the 10 Hz sensor rate
