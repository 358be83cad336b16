"""What code that has not run for a while costs here: the decision latency's floor on this machine.

Run: .venv/bin/python bench/bench_cold.py [--trials 30]

The decision's path (bench_daemon.py's latency) runs once per encounter, so it runs cold: its code
and data are no longer in the processor's caches when the trigger comes. This bench times two
pieces of that path, each after a pause of 0 (back to back), 1, 10 and 100 ms, the pause spent
asleep or spinning on the clock:

- *probe*: building the DO_SET_MODE COMMAND_LONG (``stacks.base.command_long``) and one
  ``Frame.point_to_geodetic``, a few microseconds warm;
- *entry step*: the ``AirborneEngine`` step in which a trusted track enters the caution envelope
  (10 background tracks): classification, rule, conflict check, the manoeuvre.

If spinning costs as much as sleeping, the caches are emptied by something other than this process
(a noisy neighbour on a shared processor), and only a path that touches less memory gets faster.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.common import machine
from uamcas_mav.core.airborne import AirborneEngine
from uamcas_mav.core.inputs import OwnState, TrackBatch
from uamcas_mav.daemon.stacks.base import command_long
from uamcas_mav.islands import Islands, load_islands
from uamcas_mav.mavlink.codec import Codec

PAUSES_S = (0.0, 0.001, 0.01, 0.1)


def pause(seconds: float, spin: bool) -> None:
    if not spin:
        time.sleep(seconds)
        return
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def probe_call() -> Callable[[], None]:
    frame = load_islands().geography.frame
    mav = Codec(1, 196).mav

    def call() -> None:
        command_long(mav, (1, 1), 176, 1, 4, mode=4)
        frame.point_to_geodetic(100.0, 200.0, 300.0)

    return call


def engine_ready(islands: Islands, n_bg: int = 10) -> tuple[AirborneEngine, OwnState, TrackBatch]:
    """An engine that has watched a trusted track 1,750 m ahead for 6 s, and the report moving it inside."""
    engine = AirborneEngine(islands, "multicopter")
    ids = np.arange(10_000, 10_000 + n_bg)
    bx, by = -10_000 + (np.arange(n_bg) % 50) * 400.0, 20_000 + (np.arange(n_bg) // 50) * 200.0
    own = OwnState(0.0, 0.0, 0.0, 304.8, 0.0, 30.0, 0.0, 0.0, False, 0.0)
    one = np.array([500])
    for k in range(60):
        t = k * 0.1
        own = own._replace(t_s=t)
        engine.step(t, own, TrackBatch.of(ids, t, bx, by, 304.8, 0.0, 0.0, 0.0, 1))
        engine.step(t + 0.05, own, TrackBatch.of(one, t + 0.05, np.zeros(1), np.full(1, 1750.0), 304.8, 0, 0, 0, 1))
    return engine, own, TrackBatch.of(one, 6.1, np.zeros(1), np.full(1, 1650.0), 304.8, 0.0, 0.0, 0.0, 1)


def after_pauses(trials: int, prepare: Callable[[], Callable[[], None]]) -> dict[str, list[float]]:
    """For each pause, asleep and spinning: ``prepare()`` (untimed, before the pause), then the call it
    returns timed after the pause, ``trials`` times (microseconds)."""
    out: dict[str, list[float]] = {}
    for spin in (False, True):
        for p in PAUSES_S:
            ts = []
            for _ in range(trials):
                call = prepare()
                pause(p, spin)
                t0 = time.perf_counter()
                call()
                ts.append((time.perf_counter() - t0) * 1e6)
            out[f"{'spin' if spin else 'sleep'} {p * 1e3:g} ms"] = ts
    return out


def entry_prepared(islands: Islands) -> Callable[[], None]:
    """A fresh engine one report short of its caution entry, right after a twin has run that entry
    (so that a pause of 0 times the path warm); the call is the entry step."""
    twin, (engine, own, trigger) = engine_ready(islands), engine_ready(islands)
    twin[0].step(6.1, twin[1], twin[2])

    def call() -> None:
        if not engine.step(6.1, own, trigger).manoeuvres:
            raise RuntimeError("the entry step commanded nothing: the bench's encounter is broken")

    return call


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=30)
    a = ap.parse_args()
    print(machine())
    probe, islands = probe_call(), load_islands()
    runs_of = (("probe", lambda: probe), ("entry step", lambda: entry_prepared(islands)))
    for name, prepare in runs_of:
        runs = after_pauses(a.trials, prepare)
        print(f"{name}: microseconds after a pause, {a.trials} trials each (median / p90)")
        for label, ts in runs.items():
            print(f"  {label:>14}: {np.median(ts):7.1f} / {np.percentile(ts, 90):7.1f}")


if __name__ == "__main__":
    main()
