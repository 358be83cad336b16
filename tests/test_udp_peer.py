"""The ``udpin`` peer is earned, not taken by the first to speak (``uamcas_mav/mavlink/peer.py``): the gate
on its own, a link over real sockets, and each program's udpin links (the SITL's, ``uamcas emit``'s, the
daemon's traffic input). The daemon's flights with a stranger speaking first are in
``tests/test_daemon_strangers.py``."""

from __future__ import annotations

import asyncio
import hashlib
import json
import socket
import time

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.daemon_harness import free_udp_port, log_has, process, sitl_args, stats, wait_for
from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.endpoint import parse_endpoint
from uamcas_mav.mavlink.peer import (
    ANY_HEARTBEAT,
    LOOKS_PER_ADDRESS_S,
    SENSOR,
    STRANGER_GRACE_S,
    PeerGate,
    autopilot_rule,
)
from uamcas_mav.mavlink.signing import Signing, Verifier, timestamp_of
from uamcas_mav.mavlink.udp import UdpLink

M = mavlink
KEY = hashlib.sha256(b"the vehicle's key").digest()
OTHER_KEY = hashlib.sha256(b"not the vehicle's key").digest()
A, B, C = ("127.0.0.1", 40001), ("127.0.0.1", 40002), ("127.0.0.1", 40003)


def heartbeat(system: int = 1, component: int = 1, autopilot: int = M.MAV_AUTOPILOT_ARDUPILOTMEGA,
              key: bytes | None = None, ts_unix_s: float | None = None) -> bytes:  # fmt: skip
    c = Codec(system, component)
    if key is not None:
        c.use_signing(Signing(key), 0, time.time() if ts_unix_s is None else ts_unix_s)
    return c.encode(c.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, autopilot, 0, 0, M.MAV_STATE_ACTIVE))


def adsb(component: int = 156) -> bytes:
    c = Codec(1, component)
    return c.encode(c.mav.adsb_vehicle_encode(4242, 483560000, 117830000, 0, 750_000, 9000, 1500, 0, b"DRN",
                                              M.ADSB_EMITTER_TYPE_UAV, 0, M.ADSB_FLAGS_VALID_COORDS, 0))  # fmt: skip


def verifier(require: bool = True) -> Verifier:
    v = Verifier(KEY, require)
    v.advance(timestamp_of(time.time()))
    return v


def test_the_gate_takes_only_an_autopilot_heartbeat_and_says_why_not() -> None:
    g = PeerGate(autopilot_rule())
    assert g.judge(b"hello", A, 0.0) == "not_mavlink"
    assert g.judge(heartbeat(255, 190, M.MAV_AUTOPILOT_INVALID), B, 0.1) == "not_autopilot"  # a GCS
    assert g.judge(heartbeat(1, 196, M.MAV_AUTOPILOT_INVALID), B, 0.2) == "not_autopilot"  # a companion
    assert g.judge(heartbeat(1, 2), B, 0.3) == "not_autopilot"  # an autopilot type, not component 1
    assert g.judge(adsb(), B, 0.4) == "not_autopilot"
    bad_crc = bytearray(heartbeat())
    bad_crc[-1] ^= 0xFF
    assert g.judge(bytes(bad_crc), A, 0.5) == "not_mavlink"
    assert g.judge(heartbeat(), C, 0.6) is None
    assert g.counts == {"not_mavlink": 2, "not_autopilot": 4}
    assert g.summary() == ("2 addresses sent 2 datagrams not MAVLink, 4 datagrams without an autopilot HEARTBEAT "
                           "(127.0.0.1:40001, 127.0.0.1:40002); no autopilot yet")  # fmt: skip
    # an autopilot's HEARTBEAT after other frames in one datagram earns it too (a SITL's corked step)
    assert PeerGate(autopilot_rule()).judge(adsb(1) + heartbeat(), A, 0.0) is None


def test_locked_on_the_gate_takes_only_the_vehicle_s_system() -> None:
    locked = {"system": 7}
    g = PeerGate(autopilot_rule(lambda: locked["system"]))
    assert g.judge(heartbeat(1), A, 0.0) == "not_autopilot"
    assert g.judge(heartbeat(7), A, 0.1) is None


def test_with_a_key_the_gate_takes_only_a_verified_heartbeat_and_moves_no_stream() -> None:
    v = verifier()
    g = PeerGate(autopilot_rule(), lambda: v)
    assert g.judge(heartbeat(), A, 0.0) == "unsigned"
    assert g.judge(heartbeat(key=OTHER_KEY), A, 0.1) == "bad_signature"
    assert g.judge(heartbeat(key=KEY, ts_unix_s=time.time() - 3600), A, 0.2) == "stale_stream"
    genuine = heartbeat(key=KEY)
    assert g.judge(genuine, B, 0.3) is None
    assert v.streams == {} and v.counts == {}  # judged, not taken: the link's own check takes it next
    assert v.accept(genuine)
    assert g.judge(genuine, C, 0.4) == "replay"  # the same frame again, from elsewhere
    assert "1 unsigned datagram, 1 datagram failing the signature, 1 replayed datagram, 1 datagram signed over" \
        in g.summary()  # fmt: skip


def test_a_flood_from_one_address_never_spends_another_s_looks() -> None:
    v = verifier()
    g = PeerGate(autopilot_rule(), lambda: v)
    flood = heartbeat(key=OTHER_KEY)
    verdicts = [g.judge(flood, A, 0.001 * k) for k in range(1000)]
    assert verdicts.count("bad_signature") == LOOKS_PER_ADDRESS_S and verdicts.count("not_examined") > 900
    assert g.judge(heartbeat(key=KEY), B, 0.999) is None  # the autopilot, in the same second


def test_other_rules_a_vehicle_s_links_and_a_sensor_input() -> None:
    assert PeerGate(ANY_HEARTBEAT).judge(adsb(), A, 0.0) == "no_heartbeat"
    assert PeerGate(ANY_HEARTBEAT).judge(heartbeat(255, 190, M.MAV_AUTOPILOT_INVALID), A, 0.0) is None
    assert PeerGate(SENSOR).judge(b"\xfd\x01garbage", A, 0.0) == "not_mavlink"
    assert PeerGate(SENSOR).judge(adsb(), A, 0.0) is None  # a sensor may send no HEARTBEAT


@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(min_size=1, max_size=300), min_size=1, max_size=8), st.booleans())
def test_no_garbage_earns_the_peer_and_the_autopilot_still_does(junk, signed) -> None:
    v = verifier() if signed else None
    g = PeerGate(autopilot_rule(), lambda: v)
    for k, data in enumerate(junk):
        assert g.judge(data, (A[0], 50000 + k), 0.0) is not None
    assert g.refused == len(junk)
    assert g.judge(heartbeat(key=KEY if signed else None), A, 0.5) is None


def test_the_stranger_alert_waits_out_the_grace_and_excludes_the_peer() -> None:
    g = PeerGate(autopilot_rule())
    g.judge(b"hello", A, 0.0)
    g.judge(adsb(1), B, 0.0)  # the autopilot's own first datagram, before its HEARTBEAT
    assert g.alert(None, STRANGER_GRACE_S / 2) is None
    text = g.alert(B, STRANGER_GRACE_S)  # B earned the peer meanwhile: not a stranger
    assert text == "before the autopilot, 1 address sent 1 datagram not MAVLink (127.0.0.1:40001)"
    assert g.alert(B, STRANGER_GRACE_S + 1) is None  # nothing new
    g.judge(b"again", A, 10.0)
    assert g.alert(B, 20.0) is None  # something new, within the minute
    assert g.alert(B, STRANGER_GRACE_S + 60.0) is not None


def test_a_udpin_link_answers_the_autopilot_not_the_first_sender() -> None:
    async def main() -> None:
        got: list[tuple[int, str]] = []
        port = free_udp_port()
        link = UdpLink(parse_endpoint(f"udpin:127.0.0.1:{port}"), Codec(1, 196),
                       lambda m, _: got.append((m.get_srcComponent(), m.get_type())), "master",
                       peer_rule=autopilot_rule())  # fmt: skip
        socks = [_bound() for _ in range(3)]
        stranger, gcs, autopilot = socks
        stranger_at = stranger.getsockname()
        try:
            async with link:
                to = ("127.0.0.1", port)
                stranger.sendto(b"hello", to)
                gcs.sendto(heartbeat(255, 190, M.MAV_AUTOPILOT_INVALID), to)
                autopilot.sendto(adsb(1), to)  # before its HEARTBEAT: refused too
                autopilot.sendto(heartbeat(), to)
                await _until(lambda: link.peer is not None)
                assert link.peer == autopilot.getsockname()
                stranger.sendto(heartbeat(), to)  # claims the autopilot: foreign now, never the peer
                link.send(Codec(1, 196).mav.heartbeat_encode(18, 8, 0, 0, 4))
                autopilot.settimeout(2)
                assert autopilot.recv(300)[5:7] == bytes((1, 196))  # the link answers the autopilot
                await _until(lambda: link.stats["foreign_peer"] == 1)
                # the link lost (the daemon says): earned again, from a new port, by the same test
                assert link.release_peer()
                stranger.sendto(b"hello again", to)
                rebooted = _bound()
                socks.append(rebooted)
                rebooted.sendto(heartbeat(), to)
                await _until(lambda: link.peer == rebooted.getsockname())
        finally:
            for s in socks:
                s.close()
        assert link.gate.counts == {"not_mavlink": 2, "not_autopilot": 2}
        assert link.gate.by_address[stranger_at] == {"not_mavlink": 2}
        assert got == [(1, "HEARTBEAT"), (1, "HEARTBEAT")]  # nothing of the refused reached the handler
        assert link.stats["peer_earned"] == 2 and link.stats["peer_released"] == 1
        assert link.stats["peer_refused"] == 4 and link.stats["peer_refused_not_mavlink"] == 2

    asyncio.run(main())


def _bound() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


async def _until(predicate, timeout_s: float = 5.0) -> None:
    end = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < end, "timed out"
        await asyncio.sleep(0.01)


def test_the_sitl_s_udpin_link_answers_the_ground_station_not_a_stranger(tmp_path) -> None:
    """``uamcas sitl --gcs udpin:...``: a stranger's datagram first, then a ground station's HEARTBEAT."""
    port = free_udp_port()
    args = sitl_args(free_udp_port(), "multicopter", 5.0, "--duration", "30")
    at = args.index("gcs")
    args[at - 1 : at + 1] = ["--gcs", f"udpin:127.0.0.1:{port}"]
    with process(args, tmp_path / "sitl.log"), socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:  # fmt: skip
        gcs.settimeout(0.5)
        data = b""
        end = time.monotonic() + 30
        while not data and time.monotonic() < end:  # until the SITL is up: the stranger first each time
            stranger.sendto(b"hello", ("127.0.0.1", port))
            time.sleep(0.05)
            gcs.sendto(heartbeat(255, 190, M.MAV_AUTOPILOT_INVALID), ("127.0.0.1", port))
            try:
                data = gcs.recv(65536)  # the vehicle's telemetry, to the ground station
            except TimeoutError:
                continue
        assert Codec(255, 190).decode(data), data
        stranger.setblocking(False)
        try:
            stranger.recv(65536)
            raise AssertionError("the stranger was answered")
        except BlockingIOError:
            pass


def test_uamcas_emit_follows_the_autopilot_not_a_stranger(tmp_path) -> None:
    """``uamcas emit --to udpin:...``: a stranger first, then the vehicle (the SITL's API link) sending to it."""
    port = free_udp_port()
    truth = tmp_path / "emitted.jsonl"
    scenario = "scenarios/airborne/05_drone_headon_predictable.toml"
    with process(["emit", scenario, "--to", f"udpin:127.0.0.1:{port}", "--truth", str(truth)],
                 tmp_path / "emit.log"), socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:  # fmt: skip
        wait_for(lambda: log_has(tmp_path / "emit.log", "emitter following"), 30, "the emitter's link")
        stranger.sendto(b"hello", ("127.0.0.1", port))
        stranger.sendto(heartbeat(255, 190, M.MAV_AUTOPILOT_INVALID), ("127.0.0.1", port))
        time.sleep(0.3)
        args = sitl_args(free_udp_port(), "multicopter", 5.0, "--duration", "60")
        at = args.index("api")
        args[at - 1 : at + 1] = ["--api", f"udpout:127.0.0.1:{port}"]
        with process(args, tmp_path / "sitl.log"):
            # it follows the vehicle's own state: it asked for it and got it (one truth line an update)
            wait_for(lambda: truth.exists() and len(truth.read_text().splitlines()) > 10, 30, "the vehicle followed")
    assert json.loads(truth.read_text().splitlines()[0])["own"]


def test_the_traffic_input_takes_the_sensor_not_a_stranger(tmp_path) -> None:
    """``uamcas daemon --traffic udpin:...``: a stranger first, then a sensor's ADSB_VEHICLE (no HEARTBEAT)."""
    port = free_udp_port()
    logs = tmp_path / "daemon"
    args = ["daemon", "--master", f"udpin:127.0.0.1:{free_udp_port()}", "--config", "multicopter", "--log-dir",
            str(logs), "--traffic", f"udpin:127.0.0.1:{port}"]  # fmt: skip
    with process(args, tmp_path / "daemon.log"), _bound() as stranger, _bound() as sensor:
        wait_for(lambda: log_has(tmp_path / "daemon.log", "listening on"), 30, "the daemon's links")
        stranger.sendto(b"hello", ("127.0.0.1", port))
        time.sleep(0.2)
        for _ in range(5):
            sensor.sendto(adsb(), ("127.0.0.1", port))
        wait_for(lambda: log_has(tmp_path / "daemon.log", "traffic: peer 127.0.0.1:"), 10, "the sensor earning it")
        time.sleep(0.2)
        where = "{}:{}".format(*sensor.getsockname())
    s = stats(logs)
    assert s["peer"]["traffic"]["peer"] == where, s["peer"]
    assert s["peer"]["traffic"]["refused"] == {"not_mavlink": 1}
    assert s["traffic_link"]["rx"] == 5 and s["traffic_link"]["rx_datagrams"] == 5, s["traffic_link"]
