"""The soak (issue 11): ``tests/soak.py``'s flight — the real daemon over UDP, hours of accelerated
autopilot time, ``--tracks`` churning tracks and an encounter every 10 minutes, a real mosquitto and
a QoS-1 subscriber — at ``--hours`` (10 by default). Prints the criteria and the final counters, and
draws the daemon's memory, live tracks and outbox over the flight (``--png``)."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.common import machine
from tests.mqtt_broker import broker
from tests.soak import SoakPlan, findings, plot, run_soak, unexpected_drops


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--hours", type=float, default=10.0, help="autopilot time to fly")
    p.add_argument("--tracks", type=int, default=1000)
    p.add_argument("--speedup", type=float, default=30.0)
    p.add_argument("--warmup", type=float, default=1800.0, help="autopilot seconds before the memory baseline")
    p.add_argument("--png", type=Path, default=Path("bench/soak.png"))
    p.add_argument("--json", type=Path, default=None, help="every sample and the final counters")
    a = p.parse_args()
    print(machine())
    plan = SoakPlan(hours=a.hours, tracks=a.tracks, speedup=a.speedup, warmup_s=min(a.warmup, a.hours * 1800.0))
    with tempfile.TemporaryDirectory(prefix="uamcas-soak-") as tmp:
        work = Path(tmp)
        with broker(work) as b:
            r = run_soak(plan, work, b.port)
        tlog_mb = (work / "daemon/session.tlog").stat().st_size / 1e6
        journal_kb = (work / "daemon/mqtt-outbox.jsonl").stat().st_size / 1e3
    if a.json is not None:
        a.json.write_text(r.to_json())
    plot(r, a.png)
    s = [x for x in r.samples if x["t_s"] >= plan.warmup_s]
    rss = [x["rss_mb"] for x in s]
    f = r.final
    print(f"  flown: {plan.hours:g} h of autopilot time in {r.wall_s:.0f} s ({plan.hours * 3600 / r.wall_s:.1f}x), "
          f"{r.driver['tracks_born']:,} track ids, {r.driver['encounters']} encounters; the stand-in's clock "
          f"slipped {r.driver['slips']} times, {r.driver['slipped_s']} s of wall time in all "
          f"(longest {r.driver['longest_slip_s']} s)")  # fmt: skip
    print(f"  daemon RSS: {r.samples[1]['rss_mb']:.1f} MB at the start, {rss[0]:.1f} MB after the warm-up "
          f"({plan.warmup_s / 60:.0f} min), {max(rss):.1f} MB at most after it, "
          f"{rss[-1]:.1f} MB at the end")  # fmt: skip
    print(f"  commands: {r.driver['guided']} GUIDED, {r.driver['auto']} AUTO; {f['commands']}")
    print(f"  tracks: {json.dumps({k: v for k, v in f['track_inputs'].items() if v})}; live at the end "
          f"{s[-1]['status']['counters']['tracks_live']}")  # fmt: skip
    print(f"  other drops after the warm-up, per sample (a stall of the machine, or a drift): {unexpected_drops(r)}")
    print(f"  link: {f['link']}; codec errors {f['codec']}")
    print(f"  MQTT: {r.mqtt['events']} events, last seq {r.mqtt['last_seq']}, {r.mqtt['n_missing']} missing, "
          f"{r.mqtt['duplicates']} duplicates; outbox pending at most "
          f"{max(x['status']['counters']['outbox_pending'] for x in s)}, history "
          f"{s[-1]['status']['counters']['outbox_history']}, journal {journal_kb:.0f} kB")  # fmt: skip
    print(f"  on disk: session.tlog {tlog_mb:,.0f} MB")
    print(f"  picture: {a.png}")
    bad = findings(r)
    for line in bad:
        print(f"  FAILED: {line}")
    print("  soak criteria: " + ("all met" if not bad else f"{len(bad)} not met"))
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
