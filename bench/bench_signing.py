"""Frames per second through the signature check (issue 11): the daemon's ``Codec.decode`` of datagrams
of signed GLOBAL_POSITION_INT and ADSB_VEHICLE frames (the hot ones), with the key and without it;
and ``Verifier.accept`` alone. One core, in process: the cost signing adds to every frame taken in."""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.common import machine
from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.signing import Verifier, timestamp_of

KEY = hashlib.sha256(b"bench").digest()


def frames(n: int, signed: bool) -> list[bytes]:
    ap = Codec(1, 1)
    if signed:
        ap.sign(KEY, 0, timestamp_of(time.time()))
    out = []
    for k in range(n):
        if k % 2:
            m = ap.mav.global_position_int_encode(k, 483539800, 117815600, 748000, 300000, 100, -50, 0, 9000)
        else:
            m = ap.mav.adsb_vehicle_encode(k, 483539800, 117815600, 0, 750000, 9000, 1500, 0, b"DRN00001", 14, 0,
                                           0x1F, 0)  # fmt: skip
        out.append(ap.encode(m))
    return out


def rate(fn, items: list[bytes]) -> float:
    t0 = time.perf_counter()
    for x in items:
        fn(x)
    return len(items) / (time.perf_counter() - t0)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--frames", type=int, default=200_000)
    args = p.parse_args()
    print(machine())
    signed, plain = frames(args.frames, True), frames(args.frames, False)
    rows = []
    paths = (("decode, unsigned, no key", plain, False), ("decode, signed, key checked", signed, True))
    for name, items, keyed in paths:
        c = Codec(1, 196)
        if keyed:
            c.sign(KEY, 0, timestamp_of(time.time()))
            c.verifier.require = True
        r = rate(c.decode, items)
        if keyed:
            assert c.verifier.counts["signed"] == len(items), dict(c.verifier.counts)
        rows.append((name, r))
    v = Verifier(KEY, require=True)
    rows.append(("Verifier.accept alone", rate(v.accept, signed)))
    assert v.counts["signed"] == len(signed)
    print(f"{'path':<32} {'frames/s':>12}")
    for name, r in rows:
        print(f"{name:<32} {r:>12,.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
