"""The deterministic lockstep flights' fingerprints: proof that a change left behaviour alone.

    .venv/bin/python bench/fingerprint.py [--only NAME ...] [--keep DIR] [--tree DIR]

Flies, with ``uamcas run`` (the SITL and the daemon as separate processes, in lockstep), the
10-intruder flight (``bench_lockstep.py``'s: scenario 5 with nine more drones, multicopter) and
scenario 5 for vectored thrust, plain and ``--busy-wait``, and prints per flight the sha256 (first 12
hex digits) of ``truth.jsonl``, ``daemon/events.jsonl``, the run JSON (``--json``) and the daemon's
``.tlog`` frames with their timestamps stripped (the frames in order, as bytes), with the frame
count. ``--tree DIR``: fly another checkout's code (``git worktree add DIR OLD``) with this script, so
that the two trees are measured the same way; compare the lines.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.bench_lockstep import SCENARIO_5, scenario_with  # noqa: E402
from bench.common import machine  # noqa: E402

FLIGHTS = {
    "10_intruders": ("10", "multicopter", ()),
    "s5_vectored_thrust": ("5", "vectored_thrust", ()),
    "s5_vectored_thrust_busy_wait": ("5", "vectored_thrust", ("--busy-wait",)),
}


def sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:12]


def tlog_frames(path: Path) -> tuple[int, str]:
    """The frames of a .tlog (each behind an 8-byte timestamp), their count and the hash of them in order."""
    data = path.read_bytes()
    h, n, at = hashlib.sha256(), 0, 0
    while at + 8 < len(data):
        at += 8  # the wall-clock stamp: the only thing allowed to differ
        magic, length = data[at], data[at + 1]
        size = (12 + length + (13 if data[at + 2] & 1 else 0)) if magic == 0xFD else 8 + length
        h.update(data[at : at + size])
        at += size
        n += 1
    return n, h.hexdigest()[:12]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", nargs="*", choices=sorted(FLIGHTS), default=sorted(FLIGHTS))
    ap.add_argument("--keep", type=Path, default=None, help="keep the runs' folders here")
    ap.add_argument("--tree", type=Path, default=ROOT, help="the checkout whose code flies (default: this one)")
    args = ap.parse_args()
    tree = args.tree.resolve()
    env = {**os.environ, "PYTHONPATH": str(tree)}
    print(machine())
    print(f"tree {tree}", subprocess.run(["git", "-C", str(tree), "describe", "--always", "--dirty"],
                                         capture_output=True, text=True).stdout.strip())  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        base = args.keep or Path(tmp)
        base.mkdir(parents=True, exist_ok=True)
        for name in args.only:
            which, config, extra = FLIGHTS[name]
            scenario = scenario_with(10, Path(tmp)) if which == "10" else SCENARIO_5
            work, out = base / name, base / f"{name}.json"
            cmd = [sys.executable, "-m", "uamcas_mav", "run", str(scenario), "--config", config, "--json", str(out),
                   "--workdir", str(work), *extra]  # fmt: skip
            subprocess.run(cmd, cwd=tree, env=env, check=True, timeout=900, capture_output=True, text=True)
            frames, tlog = tlog_frames(work / "daemon" / "session.tlog")
            print(f"{name}: truth {sha((work / 'truth.jsonl').read_bytes())} events "
                  f"{sha((work / 'daemon' / 'events.jsonl').read_bytes())} run-json {sha(out.read_bytes())} "
                  f"tlog {tlog} ({frames} frames)", flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
