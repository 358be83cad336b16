"""Campaign benches (issue 8): the in-process real-time factor of one flight with 1 and 10 intruders,
where its time goes (start-up, sensor, engine, kinematics, intruders), and the wall time of the full
in-process campaign (every scenario x 4 configurations x CAS on/off) with ``--jobs``.

    .venv/bin/python bench/bench_campaign.py [--trials 3] [--jobs 2] [--skip-campaign]

Prints the machine it ran on and each figure; every run is bounded (a flight is at most 2 h of sim
time, the campaign gets --timeout seconds).
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.common import machine  # noqa: E402
from uamcas_mav.islands import load_islands  # noqa: E402
from uamcas_mav.runner.inprocess import fly  # noqa: E402
from uamcas_mav.scenario import Encounter, IntruderEntry, load_scenario  # noqa: E402

SCENARIO = ROOT / "scenarios/airborne/05_drone_headon_predictable.toml"
PARTS = {  # where a flight's time goes: function name -> part
    "sweep": "sensor",
    "step (airborne.py)": "engine",
    "step (ownship.py)": "kinematics",
    "step (intruders.py)": "intruders",
    "reference_track": "reference flights",
}


def with_intruders(scenario, n: int):
    """Scenario 5 with ``n`` drones: the head-on one and n-1 others crossing L1 at 1 km steps."""
    first = scenario.intruders[0]
    extra = [
        IntruderEntry(first.track_id + k, "drone", "predictable",
                      dataclasses.replace(first.placement, direction="right", miss_m=-1000.0 * k))  # type: ignore[arg-type]
        for k in range(1, n)
    ]  # fmt: skip
    assert all(isinstance(e.placement, Encounter) for e in extra)
    return dataclasses.replace(scenario, intruders=(first, *extra))


def realtime_factor(islands, scenario, config: str, trials: int, cached: bool) -> tuple[float, float]:
    """Sim seconds per wall second. ``cached``: the route's reference flight (for D_A) already flown,
    as in a campaign worker; otherwise each flight flies it too, as one ``uamcas run --mode inprocess``."""
    refs: dict = {}
    fly(islands, scenario, config, references=refs)  # warm-up (imports, caches)
    walls = []
    sim = 0.0
    for _ in range(trials):
        t = time.perf_counter()
        r = fly(islands, scenario, config, references=refs if cached else None)
        walls.append(time.perf_counter() - t)
        sim = r.flight_time_s or 0.0
    w = statistics.median(walls)
    return sim / w, w


def profile(islands, scenario, config: str) -> dict[str, float]:
    refs: dict = {}
    fly(islands, scenario, config, references=refs)
    pr = cProfile.Profile()
    pr.enable()
    fly(islands, scenario, config, references=refs)
    pr.disable()
    st = pstats.Stats(pr)
    out: dict[str, float] = {"total": max(v[3] for v in st.stats.values())}  # type: ignore[attr-defined]
    for (file, _, name), (_, _, _, cum, _) in st.stats.items():  # type: ignore[attr-defined]
        label = f"{name} ({Path(file).name})" if name == "step" else name
        if label in PARTS:
            out[PARTS[label]] = out.get(PARTS[label], 0.0) + cum
    return out


def startup_s() -> float:
    t = time.perf_counter()
    code = "import uamcas_mav.runner.inprocess, uamcas_mav.islands as i; i.load_islands()"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)
    return time.perf_counter() - t


def campaign_wall(jobs: int, timeout_s: float) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        cmd = [sys.executable, "-m", "uamcas_mav", "campaign", "--out", tmp, "--jobs", str(jobs), "--no-progress"]
        subprocess.run(cmd, check=True, cwd=ROOT, timeout=timeout_s, stdout=subprocess.DEVNULL)
        return time.perf_counter() - t


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=600.0, help="the campaign's limit, s")
    ap.add_argument("--skip-campaign", action="store_true")
    args = ap.parse_args()
    print(machine())
    islands = load_islands()
    base = load_scenario(SCENARIO, islands)
    print(f"start-up (interpreter, imports, islands): {startup_s():.2f} s")
    for n in (1, 10):
        s = with_intruders(base, n)
        for config in ("multicopter", "vectored_thrust"):
            for cached in (True, False):
                x, w = realtime_factor(islands, s, config, args.trials, cached)
                how = "reference cached" if cached else "reference flown too"
                print(f"one flight, {n:2d} intruder(s), {config:15s}, {how:19s}: {x:6.0f}x real time ({w:.3f} s "
                      f"wall, median of {args.trials})")  # fmt: skip
    parts = profile(islands, with_intruders(base, 10), "multicopter")
    total = parts.pop("total")
    print("where a flight's time goes (multicopter, 10 intruders, reference cached, cProfile, cumulative):")
    for k, v in sorted(parts.items(), key=lambda kv: -kv[1]):
        print(f"  {k:18s} {v:6.3f} s  {100 * v / total:4.0f} %")
    print(f"  {'total':18s} {total:6.3f} s (profiled; about 2x the unprofiled wall)")
    if not args.skip_campaign:
        print(f"full campaign in process, --jobs {args.jobs}: {campaign_wall(args.jobs, args.timeout):.1f} s wall")
    return 0


if __name__ == "__main__":
    sys.exit(main())
