"""SITL benchmarks (issue 3).

1. Physics throughput in process: vehicle-steps per second (ownship + N intruders per step) for
   N = 10, 100, 1,000, with the pipeline's physics only (ownship dynamics + intruder truth), and
   with the full SITL step (plus the autopilot's telemetry and the sensor sweep with its
   ADSB_VEHICLE encoding, links left out).
2. Lockstep over UDP: simulated seconds per wall second for the multicopter's reference flight
   on route 1, the SITL in its own process and a trivial companion acknowledging every step.

Run: .venv/bin/python bench/bench_sitl.py
"""

from __future__ import annotations

import asyncio
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from sim_vehicles.intruders import PREDICTABLE, IntruderSet, IntruderSpec  # noqa: E402
from sim_vehicles.lockstep import EchoCompanion  # noqa: E402
from sim_vehicles.placement import build_ownship  # noqa: E402
from sim_vehicles.sitl import Sitl  # noqa: E402
from tests.sitl_process import free_udp_port  # noqa: E402
from uamcas_mav.islands import load_islands  # noqa: E402
from uamcas_mav.scenario import load_scenario  # noqa: E402

M = mavlink


def intruders(n: int, rng: np.random.Generator) -> list[IntruderSpec]:
    pos = rng.uniform(-5000, 5000, (n, 3))
    pos[:, 2] = rng.uniform(100, 500, n)
    vel = rng.uniform(-20, 20, (n, 3))
    vel[:, 2] = 0
    return [IntruderSpec(i + 1, 1, PREDICTABLE, 0.0, tuple(pos[i]), tuple(vel[i])) for i in range(n)]


def physics(islands, n: int, steps: int = 4000, dt: float = 0.05) -> float:
    own = build_ownship(islands, "route1", "multicopter")
    own.depart(0.0)
    world = IntruderSet(intruders(n, np.random.default_rng(0)))
    t0 = time.perf_counter()
    for k in range(steps):
        s = own.own_state()
        world.step(k * dt, dt, s.position(), s.velocity())
        own.step(dt)
    return (n + 1) * steps / (time.perf_counter() - t0)


def full_step(islands, n: int, steps: int = 400) -> float:
    scenario = load_scenario(ROOT / "scenarios/reference/route1.toml", islands)
    sitl = Sitl(islands, scenario, "multicopter", links={})
    sitl.intruders = IntruderSet(intruders(n, np.random.default_rng(0)))
    t0 = time.perf_counter()
    for _ in range(steps):
        sitl.step()
    return (n + 1) * steps / (time.perf_counter() - t0)


class MissionCompanion:
    """Uploads route 1 as a mission over the link, arms and starts it, then only acknowledges steps."""

    def __init__(self, islands, url: str) -> None:
        r = islands.geography.routes["route1"]
        self.items = [(M.MAV_CMD_NAV_TAKEOFF, r.lat_deg[0], r.lon_deg[0], 304.8)]
        self.items += [
            (M.MAV_CMD_NAV_WAYPOINT, la, lo, 304.8) for la, lo in zip(r.lat_deg[1:-1], r.lon_deg[1:-1], strict=True)
        ]
        self.items.append((M.MAV_CMD_NAV_LAND, r.lat_deg[-1], r.lon_deg[-1], 0.0))
        self.started = False
        self.landed_at: float | None = None
        self.companion = EchoCompanion(url, on_step=self.on_step, on_message=self.on_message)

    def on_step(self, t: float, link) -> None:
        if t == 0.05 and not self.started:
            link.send(link.codec.mav.mission_count_encode(1, 1, len(self.items), 0))

    def on_message(self, msg) -> None:
        link = self.companion.link
        mav = link.codec.mav
        kind = msg.get_type()
        if kind == "MISSION_REQUEST_INT":
            cmd, lat, lon, alt = self.items[msg.seq]
            link.send(
                mav.mission_item_int_encode(
                    1,
                    1,
                    msg.seq,
                    M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                    cmd,
                    0,
                    1,
                    0,
                    0,
                    0,
                    math.nan,
                    round(lat * 1e7),
                    round(lon * 1e7),
                    alt,
                )
            )
        elif kind == "MISSION_ACK" and msg.type == 0 and not self.started:
            self.started = True
            link.send(mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
            link.send(mav.command_long_encode(1, 1, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0))
        elif (
            kind == "EXTENDED_SYS_STATE"
            and self.started
            and msg.landed_state == M.MAV_LANDED_STATE_ON_GROUND
            and self.landed_at is None
            and self.companion.last_sim_time_s > 10
        ):
            self.landed_at = self.companion.last_sim_time_s


async def lockstep(islands, duration_s: float = 1400.0) -> tuple[float, float, int, float | None]:
    port = free_udp_port()
    bench = MissionCompanion(islands, f"udpin:127.0.0.1:{port}")
    async with bench.companion:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "uamcas_mav",
                "sitl",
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
                str(duration_s),
            ],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        t0 = None
        while proc.poll() is None:
            if t0 is None and bench.companion.steps > 0:
                t0 = time.perf_counter()
            await asyncio.sleep(0.01)
        wall = time.perf_counter() - (t0 or time.perf_counter())
    return duration_s, wall, bench.companion.steps, bench.landed_at


def main() -> None:
    islands = load_islands()
    print("physics throughput, vehicle-steps per second (ownship + N intruders)")
    print(f"{'N':>6} {'physics only':>14} {'full SITL step':>16}")
    for n in (10, 100, 1000):
        print(f"{n:>6} {physics(islands, n):>14,.0f} {full_step(islands, n):>16,.0f}")
    sim, wall, steps, landed = asyncio.run(lockstep(islands))
    print(
        f"lockstep over UDP: {sim:.0f} sim s in {wall:.2f} wall s = {sim / wall:.0f}x real time "
        f"({steps} steps acknowledged, touch-down at {landed} s sim)"
    )


if __name__ == "__main__":
    main()
