"""One AirborneEngine step with N live tracks, each updated every step (10 Hz sensor, 10 Hz CAS).

Run: .venv/bin/python bench/bench_engine.py [--steps 5000]
Prints median and p99 of the step time for 10 and 1,000 tracks, in two situations: a quiet sky
(every track outside the caution envelope) and an active encounter (one track inside caution,
so the tactical branch and the no-steer-into-warning check run over all the others).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.common import machine
from uamcas_mav.core.airborne import AirborneEngine
from uamcas_mav.core.inputs import OwnState, TrackBatch
from uamcas_mav.islands import load_islands


def run(n_tracks: int, steps: int, encounter: bool, seed: int = 0) -> np.ndarray:
    islands = load_islands()
    engine = AirborneEngine(islands, "vectored_thrust")
    rng = np.random.default_rng(seed)
    ids = np.arange(1, n_tracks + 1)
    rngs = rng.uniform(4_000.0, 5_500.0, n_tracks)  # outside the 3,090 m caution envelope
    if encounter:
        rngs[0] = 2_500.0
    bearing = rng.uniform(0, 2 * math.pi, n_tracks)
    speed = rng.uniform(5.0, 20.0, n_tracks)
    course = rng.uniform(0, 2 * math.pi, n_tracks)
    dt = 0.1
    times = np.empty(steps)
    for k in range(steps + 200):
        t = k * dt
        own_y = 78.0 * t
        # Tracks keep their range and bearing relative to the ownship (a steady picture).
        x = rngs * np.sin(bearing)
        y = own_y + rngs * np.cos(bearing)
        batch = TrackBatch.of(ids, t, x, y, 304.8, speed, course, 0.0, 1)
        own = OwnState(t, 0.0, own_y, 304.8, 0.0, 78.0, 0.0, 0.0, False, 0.0)
        t0 = time.perf_counter_ns()
        engine.step(t, own, batch)
        t1 = time.perf_counter_ns()
        if k >= 200:
            times[k - 200] = (t1 - t0) / 1e3
    return times


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=5000)
    args = ap.parse_args()
    print(machine())
    print(f"{'tracks':>7} {'situation':<10} {'median us':>10} {'p99 us':>10}  target")
    for n, target in ((10, 100.0), (1000, 2000.0)):
        for encounter in (False, True):
            t = run(n, args.steps, encounter)
            print(
                f"{n:>7} {'encounter' if encounter else 'quiet':<10} {np.median(t):>10.1f} "
                f"{np.percentile(t, 99):>10.1f}  <= {target:.0f} us"
            )


if __name__ == "__main__":
    main()
