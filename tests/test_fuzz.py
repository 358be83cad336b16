"""Fuzzing with hostile frames (``uamcas_mav/peers/hostile.py``): mutations of well-formed frames of
every message id the daemon or the SITL parses (bit flips, length changes, random and extreme field
values, wrong target ids, signed frames with bad signatures).

In process: every frame a codec is given comes out as a message or moves a counter, signed or not.
Over real UDP: 5,000 frames from a stranger into the daemon's autopilot link before the autopilot
speaks (refused and counted: no peer earned by them), then 50,000 (from the address it pinned, through
the proxy) and 50,000 into the SITL's ground-station link while the vehicle waits for its departure,
the genuine traffic flowing beside them: no crash, no handler error, every datagram handled or
counted as a kernel drop, the daemon's memory bounded; then the encounter is flown as ever. The
million is ``bench/bench_fuzz.py``'s."""

from __future__ import annotations

import ast
import json
import os
import re
import socket
import time
from collections import Counter
from pathlib import Path

import pytest

from tests.daemon_harness import (
    SCENARIO_5,
    UdpProxy,
    daemon_args,
    events,
    free_udp_port,
    log_has,
    process,
    sitl_args,
    stats,
    wait_for,
)
from tests.test_daemon_faults import CONFIG, SPEEDUP, executed
from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.signing import timestamp_of
from uamcas_mav.peers.hostile import DAEMON_PARSES, KINDS, SITL_PARSES, Hostile

#: 50,000 in CI; bench/bench_fuzz.py sets a million (and UAMCAS_FUZZ_REPORT, where the figures go)
FRAMES = int(os.environ.get("UAMCAS_FUZZ_FRAMES", "50000"))
RATE = 10_000  # datagrams a second into each of the two: a busy link's, not a kernel-buffer test
KEY = bytes(range(32))
BEFORE = 5_000  # frames from a stranger before the autopilot speaks
#: sim s: the departure comes after the fuzz (FRAMES / RATE s of wall time), with room for a loaded machine
DEPART_S = max(300.0, 3.0 * FRAMES / RATE * SPEEDUP)


def counted(codec: Codec) -> int:
    v = codec.verifier
    return sum(codec.errors.values()) + (sum(v.counts.values()) - v.counts["signed"] if v is not None else 0)


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signing required"])
def test_every_hostile_frame_is_a_message_or_a_count(signed) -> None:
    codec = Codec(1, 196)
    if signed:
        codec.sign(KEY, 0, timestamp_of(time.time()))
        codec.verifier.require = True
    taken: Counter[str] = Counter()
    made: Counter[str] = Counter()
    for kind, frame in Hostile(DAEMON_PARSES + SITL_PARSES, seed=3).frames(FRAMES):
        before = counted(codec)
        msgs = codec.decode(frame)
        assert msgs or counted(codec) > before, (kind, frame.hex())  # never silently gone
        taken[kind] += bool(msgs)
        made[kind] += 1
    assert set(made) == set(KINDS) and taken["truncated"] == 0
    if signed:  # nothing unsigned or badly signed gets through
        assert sum(taken.values()) == 0, taken
        assert codec.verifier.counts["bad_signature"] >= made["bad_signature"], codec.verifier.counts
    else:  # a well-formed frame is taken whatever its fields say: judging them is the reader's job
        assert taken["random_fields"] == made["random_fields"] and taken["extreme"] == made["extreme"], taken


def rss_kb(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))


def paced(sends: list[tuple[object, object]]) -> list[int]:
    """Each (send, frames) pair's frames sent, interleaved, at about RATE a second each."""
    counts = [0] * len(sends)
    start = time.monotonic()
    for k, batch in enumerate(zip(*(frames for _, frames in sends), strict=True)):
        for i, (_, frame) in enumerate(batch):
            sends[i][0](frame)
            counts[i] += 1
        if k % 250 == 249 and (ahead := start + (k + 1) / RATE - time.monotonic()) > 0:
            time.sleep(ahead)
    return counts


def link_stats(sitl_log: str, name: str) -> dict:
    return ast.literal_eval(re.search(rf"link {name}: (\{{.*\}})", sitl_log).group(1))


@pytest.mark.slow(wall_s=45)
def test_hostile_frames_into_the_daemon_and_the_sitl_then_the_encounter_is_flown(tmp_path) -> None:
    dport = free_udp_port()
    proxy = UdpProxy(dport)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.1", 0))
    stranger_port, proxy_port = stranger.getsockname()[1], proxy.daemon_side.getsockname()[1]
    logs = tmp_path / "daemon"
    late = tmp_path / "05_departing_late.toml"  # the intruder placed for the flight's real departure
    late.write_text(SCENARIO_5.read_text().replace("departure_s = 0.0", f"departure_s = {DEPART_S}"))
    sitl = sitl_args(proxy.port, CONFIG, SPEEDUP, "--duration", str(DEPART_S + 520.0), scenario=late)
    at = sitl.index("gcs")
    sitl[at - 1 : at + 1] = ["--gcs", f"udpout:127.0.0.1:{gcs.getsockname()[1]}"]
    try:
        with process(daemon_args(dport, CONFIG, logs, "--depart-at", str(DEPART_S)), tmp_path / "daemon.log") as d:
            wait_for(lambda: log_has(tmp_path / "daemon.log", "listening on"), 30, "the daemon's socket")
            # before the autopilot, from another address: refused, counted, and no peer earned by them
            (early,) = paced([(lambda f: stranger.sendto(f, proxy.daemon_addr),
                               Hostile(DAEMON_PARSES, seed=10, well_formed_from=(1, 50)).frames(BEFORE))])  # fmt: skip
            with process(sitl, tmp_path / "sitl.log") as s:
                wait_for(lambda: log_has(tmp_path / "daemon.log", "autopilot: "), 30, "the autopilot")
                _, sitl_addr = gcs.recvfrom(65536)  # the SITL's GCS link: where to send
                rss_before = rss_kb(d.pid)
                t0 = time.monotonic()
                to_daemon, to_sitl = paced([
                    (proxy.inject, Hostile(DAEMON_PARSES, seed=11, well_formed_from=(1, 50)).frames(FRAMES)),
                    (lambda f: gcs.sendto(f, sitl_addr), Hostile(SITL_PARSES, system=255, component=190, seed=12)
                     .frames(FRAMES)),
                ])  # fmt: skip
                fuzz_s = time.monotonic() - t0
                time.sleep(1.0)
                rss_after = rss_kb(d.pid)
                assert "DepartOnRoute" not in (tmp_path / "daemon.log").read_text(), "the fuzz ran into the flight"
                s.wait(timeout=2 * (DEPART_S + 520.0) / SPEEDUP + 60)  # the flight's own length, doubled
            assert d.poll() is None, "the daemon died"
    finally:
        proxy.close()
        gcs.close()
        stranger.close()
    st = stats(logs)
    link = st["link"]
    # every datagram that reached the daemon's socket: handled, refused before the autopilot earned the peer
    # (the stranger's, and the SITL's own before its first HEARTBEAT), or dropped by the kernel; all counted
    assert proxy.injected == to_daemon == FRAMES and early == BEFORE
    handled = link.get("rx_datagrams", 0) + link.get("kernel_drops", 0) + link.get("peer_refused", 0)
    assert handled == proxy.to_daemon + BEFORE, (link, proxy.to_daemon)
    peer = st["peer"]["master"]
    refused_early = sum(peer["by_address"][f"127.0.0.1:{stranger_port}"].values())
    assert refused_early + link.get("kernel_drops", 0) >= BEFORE, peer
    assert peer["peer"] == f"127.0.0.1:{proxy_port}" and peer["refused"]["not_mavlink"] > BEFORE // 4, peer
    assert link.get("handler_errors", 0) == 0, link
    # the well-formed ones came from another component: not one taken as the autopilot's
    assert st["daemon"]["command_ack_other_component"] > 100 and st["daemon"]["own_state_other_component"] > 100
    # what the kernel let through was read: broken frames counted by the codec by the ten thousand
    assert sum(st["codec"].values()) > 0.3 * (FRAMES - link.get("kernel_drops", 0)), (st["codec"], link)
    assert rss_after - rss_before < 30_000, (rss_before, rss_after)  # kB
    done = executed(logs)
    assert done[0].startswith("TurnTo") and done[-1] == "ResumeRoute", done
    assert not [e for e in events(logs) if e["phase"] in ("emergency", "collision")]
    sitl_log = (tmp_path / "sitl.log").read_text()
    g = link_stats(sitl_log, "gcs")
    assert g.get("rx_datagrams", 0) + g.get("kernel_drops", 0) == to_sitl, g
    assert g.get("handler_errors", 0) == 0, g
    assert "Traceback" not in sitl_log and "Traceback" not in (tmp_path / "daemon.log").read_text()
    if report := os.environ.get("UAMCAS_FUZZ_REPORT"):
        Path(report).write_text(json.dumps({
            "frames_each": FRAMES, "fuzz_wall_s": round(fuzz_s, 1), "rss_before_kB": rss_before,
            "rss_after_kB": rss_after, "daemon_link": link, "daemon_codec": st["codec"], "sitl_gcs_link": g,
            "sitl_decode_errors": ast.literal_eval(re.search(r"decode errors: (\{.*\})", sitl_log).group(1)),
            "manoeuvres": done,
        }, indent=1))  # fmt: skip
