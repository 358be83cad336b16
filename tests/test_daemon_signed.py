"""A signed flight on the built-in SITL: the SITL and the daemon share a key, the daemon requires
signatures, and someone on the daemon's link sends unsigned own-state, an unsigned intruder near the
route, genuine frames re-stamped into the future and genuine frames again. The flight goes on as if
they were not there; each is counted. A daemon with another key never takes the autopilot for one."""

from __future__ import annotations

import hashlib
import json

import pytest

from tests.daemon_harness import (
    M,
    UdpProxy,
    daemon_args,
    events,
    free_udp_port,
    log_has,
    process,
    sitl_args,
    wait_for,
)
from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.signing import Verifier

CONFIG = "vectored_thrust"  # scenario 5: TurnTo right at about 372 s sim
FAKE_ICAO = 0x4242


def key_file(tmp_path, phrase: str):
    f = tmp_path / f"{phrase}.key"
    f.write_text(phrase + "\n")
    return f, hashlib.sha256(phrase.encode()).digest()


def attack(proxy: UdpProxy) -> dict[str, int]:
    """What a stranger on the link without the key can send."""
    stranger = Codec(1, 1)  # claims to be the autopilot
    sensor = Codec(1, 156)
    sent = {"unsigned": 0, "forged": 0, "replayed": 0}
    for k in range(20):
        proxy.inject(stranger.encode(stranger.mav.global_position_int_encode(
            1000 * k, 480000000, 110000000, 10_000_000, 9_000_000, 0, 0, 0, 0)))  # 10 km up, 50 km away
        proxy.inject(sensor.encode(sensor.mav.adsb_vehicle_encode(
            FAKE_ICAO, 483560000, 117830000, M.ADSB_ALTITUDE_TYPE_GEOMETRIC, 750_000, 9000, 1500, 0, b"DRN04242",
            M.ADSB_EMITTER_TYPE_UAV, 0, M.ADSB_FLAGS_VALID_COORDS | M.ADSB_FLAGS_VALID_ALTITUDE, 0)))  # fmt: skip
        sent["unsigned"] += 2
    genuine = [m for m in proxy.to_daemon_frames() if m[2] & M.MAVLINK_IFLAG_SIGNED][-5:]
    for frame in genuine:  # the signature kept, the timestamp moved a year ahead
        ts = int.from_bytes(frame[-12:-6], "little") + 365 * 86400 * 100_000
        proxy.inject(frame[:-12] + ts.to_bytes(6, "little") + frame[-6:])
        sent["forged"] += 1
        proxy.inject(frame)  # and as it was: already seen
        sent["replayed"] += 1
    return sent


@pytest.mark.slow(wall_s=25)
def test_a_signed_flight_ignores_what_a_stranger_sends(tmp_path) -> None:
    key, raw = key_file(tmp_path, "uamcas signed flight")
    dport = free_udp_port()
    proxy = UdpProxy(dport)
    logs = tmp_path / "daemon"
    signed = ("--signing-key", str(key))
    try:
        with process(daemon_args(dport, CONFIG, logs, "--depart-at", "0", *signed, "--require-signing"),
                     tmp_path / "daemon.log") as daemon:  # fmt: skip
            wait_for(lambda: log_has(tmp_path / "daemon.log", "listening on"), 30, "the daemon's socket")
            with process(sitl_args(proxy.port, CONFIG, 20.0, *signed), tmp_path / "sitl.log"):
                wait_for(lambda: any(e["action"].startswith("DepartOnRoute") for e in events(logs)), 60,
                         "the departure")
                sent = attack(proxy)
                wait_for(lambda: [e for e in events(logs) if e["action"].startswith("TurnTo")
                                  and e.get("status") == "executed"], 90, "the avoidance")  # fmt: skip
                more = attack(proxy)
            assert daemon.poll() is None, "the daemon died"
    finally:
        proxy.close()
    ev = events(logs)
    assert not [e for e in ev if e.get("track") == FAKE_ICAO], "an unsigned intruder became a track"
    turn = next(e for e in ev if e["action"].startswith("TurnTo"))
    assert turn["track"] != FAKE_ICAO
    # every frame the daemon sent is signed with the key, and verifies
    check = Verifier(raw)
    out = proxy.daemon_frames()
    assert out and all(f[2] & M.MAVLINK_IFLAG_SIGNED for f in out)
    assert all(check.accept(f) for f in out), dict(check.counts)
    counts = wait_for(lambda: _signing(logs), 10, "stats.json")["master"]
    assert counts["unsigned_dropped"] >= sent["unsigned"] + more["unsigned"], counts
    assert counts["bad_signature"] >= sent["forged"] + more["forged"], counts
    assert counts["replay"] >= sent["replayed"] + more["replayed"], counts
    assert counts["signed"] > 1000 and counts.get("stale_stream", 0) == 0, counts


def test_a_daemon_with_another_key_never_takes_the_autopilot(tmp_path) -> None:
    key, _ = key_file(tmp_path, "the vehicle's key")
    wrong, _ = key_file(tmp_path, "not the vehicle's key")
    dport = free_udp_port()
    logs = tmp_path / "daemon"
    log = tmp_path / "daemon.log"
    with process(daemon_args(dport, CONFIG, logs, "--depart-at", "0", "--signing-key", str(wrong)), log):
        wait_for(lambda: log_has(log, "listening on"), 30, "the daemon's socket")
        with process(sitl_args(dport, CONFIG, 20.0, "--signing-key", str(key)), tmp_path / "sitl.log"):
            wait_for(lambda: log_has(log, "is the key the vehicle's?"), 20,
                     "the daemon saying why it has no autopilot")
    text = log.read_text()
    assert "datagrams failing the signature" in text and "no autopilot yet" in text, text[-2000:]
    assert "autopilot: " not in text and "DepartOnRoute" not in text, text[-2000:]
    # the SITL's heartbeats (a stock link streams nothing unasked), none taken: refused before the peer, the
    # link's verifier never moved by them
    refused = json.loads((logs / "stats.json").read_text())["peer"]["master"]
    assert refused["peer"] is None and refused["refused"]["bad_signature"] >= 5, refused
    assert _signing(logs)["master"].get("signed", 0) == 0


def _signing(logs):
    f = logs / "stats.json"
    return json.loads(f.read_text())["signing"] if f.exists() else None
