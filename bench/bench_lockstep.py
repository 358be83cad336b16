"""Lockstep over UDP with the real daemon (issue 9): ``uamcas run SCENARIO --mode mavlink`` — the SITL
and the CAS daemon as separate processes, every step acknowledged — timed as a whole, for scenario 5
(the multicopter's head-on drone) with 0, 1, 10 and 100 intruders (the head-on one and others
crossing L1 1 km apart, as ``bench_campaign.with_intruders``; 0: the route's reference flight).

    .venv/bin/python bench/bench_lockstep.py [--counts 0 1 10 100] [--busy-wait 10 ...] [--timeout 600]

``--busy-wait N ...``: those counts flown a second time with ``uamcas run --busy-wait`` (the pair on a
processor each, polling instead of sleeping; needs two free processors to mean anything).

Prints the machine, then per count: simulated flight seconds, wall seconds of the whole command
(start-up, the truth file and the metrics included) and their ratio, and the lockstep's own speed
(simulated seconds over the wall seconds of the SITL's stepping loop, from its log) with the number of
handshakes, the wall time of one, and the CPU time each process spent per handshake (the SITL's in its
loop, the daemon's since its link opened: start-up and the last steps after the loop included).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.common import machine  # noqa: E402

SCENARIO_5 = ROOT / "scenarios/airborne/05_drone_headon_predictable.toml"
REFERENCE = ROOT / "scenarios/reference/route1.toml"


def scenario_with(n: int, tmp: Path) -> Path:
    """Scenario 5's file with ``n`` intruders: the head-on drone, then n-1 crossing from the right."""
    if n == 0:
        return REFERENCE
    text = SCENARIO_5.read_text()
    head, first = text.split("[[intruders]]", 1)
    extra = "".join(
        f"\n[[intruders]]\nid = {1 + k}\nclass = \"drone\"\nbehaviour = \"predictable\"\n[intruders.encounter]\n"
        f"location = \"L1\"\ndirection = \"right\"\nspeed_m_s = 15.0\nmiss_m = {-1000.0 * k}\nlead_s = 300.0\n"
        for k in range(1, n)
    )  # fmt: skip
    path = tmp / f"05_with_{n}.toml"
    path.write_text(head + "[[intruders]]" + first + extra)
    return path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--counts", type=int, nargs="*", default=[0, 1, 10, 100])
    ap.add_argument("--busy-wait", type=int, nargs="*", default=[], metavar="N", help="also fly these busy-waiting")
    ap.add_argument("--timeout", type=float, default=600.0, help="per run, s")
    args = ap.parse_args()
    print(machine())
    runs = [(n, False) for n in args.counts] + [(n, True) for n in args.busy_wait]
    with tempfile.TemporaryDirectory() as tmp:
        for n, busy in runs:
            label = f"{n:4d} intruders{', busy-waiting' if busy else ''}"
            path = scenario_with(n, Path(tmp))
            out, work = Path(tmp) / f"r{n}{busy}.json", Path(tmp) / f"w{n}{busy}"
            cmd = [sys.executable, "-m", "uamcas_mav", "run", str(path), "--config", "multicopter", "--json", str(out),
                   "--workdir", str(work), *(["--busy-wait"] if busy else [])]  # fmt: skip
            t = time.perf_counter()
            try:
                subprocess.run(cmd, cwd=ROOT, check=True, timeout=args.timeout, capture_output=True, text=True)
            except subprocess.TimeoutExpired:
                print(f"{label}: gave up after {args.timeout:.0f} s")
                continue
            except subprocess.CalledProcessError as e:
                print(f"{label}: uamcas run exited {e.returncode}: {e.stderr.strip().splitlines()[-1:]}")
                continue
            wall = time.perf_counter() - t
            sim = json.loads(out.read_text())["flight_time_s"]
            loop = re.search(r"\((\d+) handshakes, (\d+)x real time, ([\d.]+) CPU s of ([\d.]+) wall s\)",
                             (work / "sitl.log").read_text())
            lockstep = ""
            if loop:
                n_hs, wall_loop = int(loop[1]), float(loop[4])
                daemon_cpu = json.loads((work / "daemon" / "stats.json").read_text()).get("cpu_s") or math.nan
                sitl_us, daemon_us = 1e6 * float(loop[3]) / n_hs, 1e6 * daemon_cpu / n_hs
                lockstep = (f"; the lockstep loop {loop[2]}x ({n_hs} handshakes, {1e6 * wall_loop / n_hs:.0f} us each: "
                            f"SITL CPU {sitl_us:.0f} us, daemon CPU {daemon_us:.0f} us)")
            print(f"{label}: {sim:7.1f} sim s in {wall:6.2f} wall s = {sim / wall:5.0f}x real time "
                  f"(the whole command){lockstep}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
