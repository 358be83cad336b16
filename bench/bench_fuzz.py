"""A million hostile frames (issue 11): through the daemon's codec in process (frames a second, every
frame a message or a count), then into the daemon and the SITL over UDP while the vehicle waits for
its departure — ``tests/test_fuzz.py``'s flight at ``--frames`` each (its assertions hold: no crash,
every datagram accounted for, memory bounded, the encounter flown afterwards) — and its figures."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.common import machine
from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.signing import timestamp_of
from uamcas_mav.peers.hostile import DAEMON_PARSES, SITL_PARSES, Hostile

ROOT = Path(__file__).resolve().parents[1]
TEST = "tests/test_fuzz.py::test_hostile_frames_into_the_daemon_and_the_sitl_then_the_encounter_is_flown"


def in_process(n: int, signed: bool) -> None:
    codec = Codec(1, 196)
    if signed:
        codec.sign(bytes(range(32)), 0, timestamp_of(time.time()))
        codec.verifier.require = True
    frames = [f for _, f in Hostile(DAEMON_PARSES + SITL_PARSES, seed=5).frames(n)]
    taken = 0
    t0 = time.perf_counter()
    for f in frames:
        taken += len(codec.decode(f))
    dt = time.perf_counter() - t0
    counts = Counter(codec.errors)
    if codec.verifier is not None:
        counts.update({k: v for k, v in codec.verifier.counts.items() if v})
    print(f"  codec{' (signing required)' if signed else ''}: {n:,} frames in {dt:.1f} s = {n / dt:,.0f}/s; "
          f"messages {taken:,}; counted {dict(counts)}")  # fmt: skip


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--frames", type=int, default=1_000_000, help="hostile frames into each of daemon and SITL")
    p.add_argument("--no-flight", action="store_true", help="the in-process part only")
    args = p.parse_args()
    print(machine())
    in_process(args.frames, signed=False)
    in_process(args.frames, signed=True)
    if args.no_flight:
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "fuzz.json"
        env = {**os.environ, "UAMCAS_FUZZ_FRAMES": str(args.frames), "UAMCAS_FUZZ_REPORT": str(report)}
        cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:xdist", "-p", "no:cacheprovider", TEST]
        t0 = time.monotonic()
        r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=3600)
        wall = time.monotonic() - t0
        if r.returncode != 0 or not report.exists():
            print(f"  flight: FAILED after {wall:.0f} s\n{r.stdout[-3000:]}")
            return 1
        rep = json.loads(report.read_text())
    print(f"  flight: passed in {wall:.0f} s; {rep['frames_each']:,} hostile frames into each of the daemon and the "
          f"SITL in {rep['fuzz_wall_s']} s")  # fmt: skip
    print(f"  daemon: link {rep['daemon_link']}; codec {rep['daemon_codec']}")
    print(f"  daemon RSS {rep['rss_before_kB'] / 1024:.1f} MB before, {rep['rss_after_kB'] / 1024:.1f} MB after")
    print(f"  SITL: gcs link {rep['sitl_gcs_link']}; decode errors {rep['sitl_decode_errors']}")
    print(f"  then flown: {rep['manoeuvres']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
