"""The daemon's ADSB_VEHICLE as rows (``Codec.decode(rows=...)``, ``UdpLink.take_rows``,
``Daemon._on_adsb_row``, ``TrackCollector.add_wire``) against the same datagrams as messages: the same
track rows, the same counts (the daemon's, the collector's, the link's, the streams'), the same
frames tapped for the .tlog, in the same order; reports valid, out of range, without coordinates,
from another system, with any callsign bytes, mixed with other messages and corrupted frames."""

from __future__ import annotations

import logging
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.daemon.app import ADSB_ROWS, Daemon
from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.endpoint import parse_endpoint
from uamcas_mav.mavlink.udp import UdpLink

ADDR = ("127.0.0.1", 14555)
u8, u16, u32 = st.integers(0, 255), st.integers(0, 2**16 - 1), st.integers(0, 2**32 - 1)
i16, i32 = st.integers(-(2**15), 2**15 - 1), st.integers(-(2**31), 2**31 - 1)
callsigns = st.binary(max_size=9) | st.sampled_from([b"DRN00001", b"BRD00002", b"UNK00003", b"DR\0N", b"\xffRN1"])
adsb = st.builds(
    mavlink.MAVLink_adsb_vehicle_message,
    u32.map(lambda v: v & 0xFFFFFF),
    st.integers(-900_000_001, 900_000_001) | i32,  # lat: in range and beyond
    st.integers(-1_800_000_001, 1_800_000_001) | i32,
    st.sampled_from([0, 1]) | u8,  # altitude_type: pressure, geometric, anything
    i32,
    st.integers(0, 36001) | u16,  # heading
    u16,
    i16,
    callsigns,
    st.sampled_from([0, 14]) | u8,  # emitter type: none, UAV, anything
    u8,
    st.sampled_from([0x1FF, 0x1FE, 0x01]) | u16,  # flags: with and without valid coordinates
    u16,
)  # fmt: skip
others = st.one_of(
    st.builds(mavlink.MAVLink_sys_status_message, u32, u32, u32, u16, u16, i16, st.integers(-1, 100), u16, u16,
              u16, u16, u16, u16),  # the fast path's, only the autopilot's counts
    st.builds(mavlink.MAVLink_command_ack_message, u16, u8, u8, i32, u8, u8),  # pymavlink's
    st.builds(mavlink.MAVLink_statustext_message, u8, st.binary(min_size=1, max_size=50)),
)  # fmt: skip


@st.composite
def datagrams(draw) -> list[bytes]:
    out = []
    for _ in range(draw(st.integers(1, 12))):
        data = b""
        for _ in range(draw(st.integers(1, 4))):
            mav = mavlink.MAVLink(None, srcSystem=draw(st.sampled_from([1, 1, 1, 2])),
                                  srcComponent=draw(st.sampled_from([1, 156, 1])))  # fmt: skip
            msg = draw(adsb | others)
            frame = bytes(msg.pack(mav))
            if draw(st.integers(0, 9)) == 0:  # a corrupted frame: the rest of the datagram goes to pymavlink
                k = draw(st.integers(0, len(frame) - 1))
                frame = frame[:k] + bytes([frame[k] ^ draw(st.integers(1, 255))]) + frame[k + 1 :]
            data += frame
        out.append(data)
    return out


def _daemon_and_link(islands, tmp: Path, rows: bool, autopilot: int | None) -> tuple[Daemon, UdpLink, list[bytes]]:
    d = Daemon(islands, "multicopter", parse_endpoint("udpin:127.0.0.1:14999"), log_dir=tmp)
    d.session.system = autopilot
    link = UdpLink(parse_endpoint("udpin:127.0.0.1:14998"), d.codec, d.intake.message, "master")
    link.peer = ADDR
    tapped: list[bytes] = []
    link.tap = tapped.append
    if rows:
        link.take_rows(ADSB_ROWS, d._on_adsb_row)
    return d, link, tapped


def _observed(d: Daemon, link: UdpLink, tapped: list[bytes]) -> dict:
    streams = {k: (s.received, s.last_seen_s is None) for k, s in d.streams.streams.items()}
    return {"rows": list(d.tracks._rows), "tracks": dict(d.tracks.stats), "daemon": dict(d.stats),
            "link": dict(link.stats), "seen": set(link.systems_seen), "tapped": list(tapped), "streams": streams,
            "step": d._step_pending, "codec": dict(d.codec.errors)}  # fmt: skip


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(datagrams(), st.sampled_from([1, None]))
def test_rows_are_what_messages_give(islands, tmp_path, grams, autopilot) -> None:
    runs = {}
    for rows in (False, True):
        d, link, tapped = _daemon_and_link(islands, tmp_path / str(rows), rows, autopilot)
        for data in grams:
            link._received(data, ADDR)
        runs[rows] = _observed(d, link, tapped)
    assert runs[True] == runs[False]


def test_a_valid_report_is_a_track_row_either_way(islands, tmp_path) -> None:
    """An anchor for the property: one report in, one row out, on both lanes."""
    c = Codec(1, 156)
    data = c.encode(c.mav.adsb_vehicle_encode(77, 480000000, 117000000, mavlink.ADSB_ALTITUDE_TYPE_GEOMETRIC, 300000,
                                              9000, 1500, -20, b"DRN00077", 14, 2, 0x1FF, 0))  # fmt: skip
    for rows in (False, True):
        d, link, _ = _daemon_and_link(islands, tmp_path / str(rows), rows, 1)
        link._received(data, ADDR)
        assert d.tracks._rows == [(77, -2.0, 480000000, 117000000, 300000, 1500, 9000, -20, 1)]


def test_a_row_handler_that_raises_is_counted_and_the_burst_goes_on(islands, tmp_path, caplog) -> None:
    _, link, tapped = _daemon_and_link(islands, tmp_path, True, 1)

    def broken(row, link) -> None:
        raise RuntimeError("boom")

    link.take_rows(ADSB_ROWS, broken)
    c = Codec(1, 156)
    report = c.encode(c.mav.adsb_vehicle_encode(5, 0, 0, 1, 0, 0, 0, 0, b"DRN00005", 14, 0, 0x1FF, 0))
    ack = c.encode(c.mav.command_ack_encode(176, 0, 0, 0, 255, 0))
    with caplog.at_level(logging.ERROR):
        link._received(report + ack, ADDR)
    assert link.stats["handler_errors"] == 1 and link.stats["rx"] == 2 and len(tapped) == 2
    assert "error handling ADSB_VEHICLE" in caplog.text


def test_no_rows_with_a_key() -> None:
    """With a signing key every frame's signature is checked on its message: the codec gives no rows."""
    c = Codec(1, 156)
    data = c.encode(c.mav.adsb_vehicle_encode(5, 0, 0, 1, 0, 0, 0, 0, b"DRN00005", 14, 0, 0x1FF, 0))
    assert type(Codec(255, 0).decode(data, ADSB_ROWS)[0]) is tuple
    keyed = Codec(255, 0)
    keyed.sign(bytes(range(32)), 0, 1)
    [msg] = keyed.decode(data, ADSB_ROWS)
    assert msg.get_type() == "ADSB_VEHICLE" and msg.ICAO_address == 5
