"""MAVLink 2 signing: keys as MAVProxy makes them, signed frames through the codec, and the order of the
check — signature first, then the stream's timestamp — so that a forged frame changes nothing."""

from __future__ import annotations

import hashlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.signing import NEW_STREAM_WINDOW, SigningKeyError, load_key, signature, timestamp_of

KEY = hashlib.sha256(b"uamcas test key").digest()
NOW = timestamp_of(1_797_000_000.0)  # 2026-12


def autopilot(key: bytes = KEY, ts: int = NOW, link: int = 0) -> Codec:
    c = Codec(1, 1)
    c.sign(key, link, ts)
    return c


def daemon(*, require: bool = True, key: bytes = KEY) -> Codec:
    c = Codec(1, 196)
    c.sign(key, 0, NOW)
    assert c.verifier is not None
    c.verifier.require = require
    return c


def heartbeat(c: Codec) -> bytes:
    return c.encode(c.mav.heartbeat_encode(2, 3, 0, 4, 4))


def forged(frame: bytes, timestamp: int) -> bytes:
    """The frame with another timestamp and its old signature: what an attacker without the key sends."""
    return frame[:-12] + timestamp.to_bytes(6, "little") + frame[-6:]


def test_a_key_file_is_64_hex_digits_or_a_passphrase_hashed_as_mavproxy_does(tmp_path) -> None:
    from MAVProxy.modules.mavproxy_signing import SigningModule

    (hexfile := tmp_path / "k.hex").write_text(KEY.hex().upper() + "\n")
    assert load_key(hexfile) == KEY
    (phrase := tmp_path / "k.txt").write_text("correct horse battery staple\n")
    assert load_key(phrase) == SigningModule.passphrase_to_key(None, "correct horse battery staple")
    (empty := tmp_path / "e").write_text("  \n")
    with pytest.raises(SigningKeyError, match="empty"):
        load_key(empty)
    with pytest.raises(SigningKeyError, match="No such file"):
        load_key(tmp_path / "missing")


def test_signed_frames_pass_with_the_key_and_not_without() -> None:
    ap, cas = autopilot(), daemon()
    frame = heartbeat(ap)
    assert frame[2] & mavlink.MAVLINK_IFLAG_SIGNED and len(frame) == 12 + frame[1] + 13
    assert [m.get_type() for m in cas.decode(frame)] == ["HEARTBEAT"]
    other = daemon(key=hashlib.sha256(b"another").digest())
    assert other.decode(frame) == [] and other.verifier.counts["bad_signature"] == 1


def test_a_forged_future_timestamp_changes_nothing() -> None:
    """pymavlink's own check stores the forged timestamp before the signature fails; then the genuine
    frames after it are 'replays'. Here they still pass."""
    ap, cas = autopilot(), daemon()
    first = heartbeat(ap)
    assert cas.decode(first)
    before = dict(cas.verifier.streams), cas.verifier.timestamp
    future = NOW + 10**12  # about four months ahead
    assert cas.decode(forged(heartbeat(ap), future)) == []
    assert cas.verifier.counts["bad_signature"] == 1
    assert (dict(cas.verifier.streams), cas.verifier.timestamp) == before
    genuine = [heartbeat(ap) for _ in range(5)]
    assert all(len(cas.decode(f)) == 1 for f in genuine)

    # pymavlink's check on the same frames: the forgery poisons the stream
    naive = mavlink.MAVLink(None)
    naive.robust_parsing = True
    naive.signing.secret_key, naive.signing.timestamp = KEY, NOW

    def types(frame: bytes) -> list[str]:
        return [m.get_type() for m in naive.parse_buffer(bytes(frame)) or []]

    assert types(first) == ["HEARTBEAT"]
    assert types(forged(heartbeat(ap), future)) == ["BAD_DATA"]
    assert types(heartbeat(ap)) == ["BAD_DATA"]  # rejected as old: the weakness this module avoids


def test_replays_and_stale_new_streams_are_dropped_and_counted() -> None:
    ap, cas = autopilot(), daemon()
    frame = heartbeat(ap)
    assert cas.decode(frame) and cas.decode(frame) == []
    assert cas.verifier.counts["replay"] == 1
    old = autopilot(ts=NOW - NEW_STREAM_WINDOW - 100, link=7)  # a new stream, more than a minute behind
    assert cas.decode(heartbeat(old)) == [] and cas.verifier.counts["stale_stream"] == 1
    recent = autopilot(ts=NOW - NEW_STREAM_WINDOW + 100, link=8)
    assert cas.decode(heartbeat(recent))


def test_what_we_send_follows_a_verified_clock_ahead_of_ours_and_never_a_forged_one() -> None:
    """A vehicle whose clock runs ahead (ArduPilot SITL at 20x: its signing time is its GPS time) takes
    a new stream only within a minute of its clock: our frames must follow its verified timestamps."""
    ahead = NOW + 20 * NEW_STREAM_WINDOW
    ap, cas = autopilot(ts=ahead), daemon()
    assert cas.decode(forged(heartbeat(ap), ahead + 10**9)) == []  # not verified: does not move us
    assert timestamp_of_frame(heartbeat(cas)) < NOW + 100
    assert cas.decode(heartbeat(ap))
    sent = heartbeat(cas)
    assert timestamp_of_frame(sent) > ahead
    vehicle = Codec(1, 1)
    vehicle.sign(KEY, 0, ahead)
    assert vehicle.decode(sent), vehicle.verifier.counts  # the vehicle takes our new stream


def timestamp_of_frame(frame: bytes) -> int:
    return int.from_bytes(frame[-12:-6], "little")


def test_unsigned_frames_are_dropped_only_when_signing_is_required() -> None:
    plain = Codec(1, 1)
    hb = heartbeat(plain)
    radio = plain.encode(plain.mav.radio_status_encode(200, 190, 90, 10, 5, 0, 0))
    strict, lax = daemon(require=True), daemon(require=False)
    assert strict.decode(hb) == [] and strict.verifier.counts["unsigned_dropped"] == 1
    assert [m.get_type() for m in strict.decode(radio)] == ["RADIO_STATUS"]  # the radio cannot sign
    assert lax.decode(hb) and lax.verifier.counts["unsigned"] == 1


def test_a_datagram_of_several_frames_keeps_only_the_genuine_ones() -> None:
    ap, cas = autopilot(), daemon()
    good1, bad, good2 = heartbeat(ap), bytearray(heartbeat(ap)), heartbeat(ap)
    bad[-1] ^= 0x01
    unsigned = heartbeat(Codec(1, 1))
    msgs = cas.decode(good1 + bytes(bad) + unsigned + good2)
    assert [m.get_seq() for m in msgs] == [good1[4], good2[4]]
    assert cas.verifier.counts["bad_signature"] == 1 and cas.verifier.counts["unsigned_dropped"] == 1


def test_the_stream_path_verifies_frames_split_across_reads() -> None:
    ap, cas = autopilot(), daemon()
    data = b"".join(heartbeat(ap) for _ in range(3)) + forged(heartbeat(ap), NOW + 10**9)
    got = [m for k in range(0, len(data), 7) for m in cas.decode_stream(data[k : k + 7])]
    assert len(got) == 3 and cas.verifier.counts["bad_signature"] == 1


def test_the_signature_covers_the_frame_from_its_start_byte_through_the_timestamp() -> None:
    frame = heartbeat(autopilot())
    assert signature(KEY, frame[:-6]) == frame[-6:]


@settings(max_examples=300, deadline=None)
@given(at=st.integers(0, 10_000), bit=st.integers(0, 7))
def test_any_flipped_bit_of_a_signed_frame_is_refused(at: int, bit: int) -> None:
    ap, cas = autopilot(), daemon()
    frame = bytearray(ap.encode(ap.mav.global_position_int_encode(1000, 483539800, 117815600, 748000, 300000,
                                                                   100, -50, 0, 9000)))  # fmt: skip
    frame[at % len(frame)] ^= 1 << bit
    assert cas.decode(bytes(frame)) == []
