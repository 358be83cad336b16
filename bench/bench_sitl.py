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
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.common import Deadline, machine  # noqa: E402
from sim_vehicles.intruders import PREDICTABLE, IntruderSet, IntruderSpec  # noqa: E402
from sim_vehicles.lockstep import MissionStarter  # noqa: E402
from sim_vehicles.placement import build_ownship  # noqa: E402
from sim_vehicles.sitl import Sitl  # noqa: E402
from uamcas_mav.islands import load_islands  # noqa: E402
from uamcas_mav.runner.processes import free_udp_port  # noqa: E402
from uamcas_mav.scenario import load_scenario  # noqa: E402

M = mavlink


def intruders(n: int, rng: np.random.Generator) -> list[IntruderSpec]:
    pos = rng.uniform(-5000, 5000, (n, 3))
    pos[:, 2] = rng.uniform(100, 500, n)
    vel = rng.uniform(-20, 20, (n, 3))
    vel[:, 2] = 0
    return [IntruderSpec(i + 1, 1, PREDICTABLE, 0.0, tuple(pos[i]), tuple(vel[i])) for i in range(n)]


def world_of(islands, n: int) -> IntruderSet:
    caution_m = islands.configurations["multicopter"].envelope.caution_m
    return IntruderSet(intruders(n, np.random.default_rng(0)), islands.intruders, caution_m)


def physics(islands, n: int, steps: int = 4000, dt: float = 0.05) -> float:
    own = build_ownship(islands, "route1", "multicopter")
    own.depart(0.0)
    world = world_of(islands, n)
    t0 = time.perf_counter()
    for k in range(steps):
        s = own.own_state()
        world.step(k * dt, dt, s.position(), s.velocity())
        own.step(dt)
    return (n + 1) * steps / (time.perf_counter() - t0)


def full_step(islands, n: int, steps: int = 400) -> float:
    scenario = load_scenario(ROOT / "scenarios/reference/route1.toml", islands)
    sitl = Sitl(islands, scenario, "multicopter", links={})
    sitl.intruders = world_of(islands, n)
    t0 = time.perf_counter()
    for _ in range(steps):
        sitl.step()
    return (n + 1) * steps / (time.perf_counter() - t0)


async def lockstep(islands, duration_s: float = 1400.0, timeout_s: float = 240.0) -> tuple[float, float, int]:
    port = free_udp_port()
    # the daemon's 10 Hz streams, so that the companion is consulted as often as the daemon is
    hz = {mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0, mavlink.MAVLINK_MSG_ID_ATTITUDE: 10.0}
    bench = MissionStarter(islands, "route1", f"udpin:127.0.0.1:{port}", start_at_s=0.05, streams_hz=hz)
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
        deadline = Deadline(timeout_s, f"the lockstep SITL to fly {duration_s:.0f} sim s")
        while proc.poll() is None:
            if t0 is None and bench.companion.steps > 0:
                t0 = time.perf_counter()
            if deadline.expired:
                proc.kill()
                proc.wait()
                deadline.check()
            await asyncio.sleep(0.01)
        wall = time.perf_counter() - (t0 or time.perf_counter())
        if proc.returncode != 0 or not bench.companion.steps:
            raise RuntimeError(f"the lockstep SITL exited {proc.returncode} after {bench.companion.steps} steps")
    return duration_s, wall, bench.companion.steps


def main() -> None:
    print(machine())
    islands = load_islands()
    print("physics throughput, vehicle-steps per second (ownship + N intruders)")
    print(f"{'N':>6} {'physics only':>14} {'full SITL step':>16}")
    for n in (10, 100, 1000):
        print(f"{n:>6} {physics(islands, n):>14,.0f} {full_step(islands, n):>16,.0f}")
    sim, wall, steps = asyncio.run(lockstep(islands))
    print(
        f"lockstep over UDP: {sim:.0f} sim s in {wall:.2f} wall s = {sim / wall:.0f}x real time "
        f"({steps} handshakes: the companion asks for the daemon's 10 Hz streams)"
    )


if __name__ == "__main__":
    main()
