"""The codec's fast path for the hot messages decodes exactly what pymavlink decodes: valid datagrams,
truncated ones, corrupted ones, mixed with other messages, signed and MAVLink 1 frames; and with a
key, the signature check takes and counts the same frames either way."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.mavlink.codec import _ENCODE_FAST, FAST_IDS, Codec

u8, u16, u32 = st.integers(0, 255), st.integers(0, 2**16 - 1), st.integers(0, 2**32 - 1)
i16, i32 = st.integers(-(2**15), 2**15 - 1), st.integers(-(2**31), 2**31 - 1)


def _frames(mav: mavlink.MAVLink) -> st.SearchStrategy[bytes]:
    def encoded(msg: mavlink.MAVLink_message) -> bytes:
        buf = bytes(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256
        return buf

    adsb = st.builds(mavlink.MAVLink_adsb_vehicle_message, u32.map(lambda v: v & 0xFFFFFF), i32, i32, u8, i32,
                     u16, u16, i16, st.binary(max_size=9), u8, u8, u16, u16)  # zeros inside too
    gpi = st.builds(mavlink.MAVLink_global_position_int_message, u32, i32, i32, i32, i32, i16, i16, i16, u16)
    hb = st.builds(mavlink.MAVLink_heartbeat_message, u8, u8, u8, u32, u8, st.just(3))
    ts = st.builds(mavlink.MAVLink_timesync_message, st.integers(-(2**63), 2**63 - 1),
                   st.integers(-(2**63), 2**63 - 1))
    f32 = st.floats(width=32, allow_nan=False)  # NaN decodes alike but never compares equal
    att = st.builds(mavlink.MAVLink_attitude_message, u32, f32, f32, f32, f32, f32, f32)
    other = st.builds(mavlink.MAVLink_command_ack_message, u16, u8, u8, i32, u8, u8)  # the slow path's
    every = [any_message(mavlink.mavlink_map[i]) for i in FAST_IDS]  # whatever joins the fast path later too
    return st.one_of(adsb, gpi, att, hb, ts, other, *every).map(encoded)  # fmt: skip


def any_message(cls: type, nan: bool = False) -> st.SearchStrategy[mavlink.MAVLink_message]:
    """A message of ``cls`` with any value in every field (extensions included): a payload's worth of
    random bytes, as the wire would carry them; NaN floats only with ``nan`` (they never compare equal)."""
    def build(payload: bytes) -> mavlink.MAVLink_message:
        wire = cls.unpacker.unpack(payload)
        return cls(*(wire[j] for j in cls.orders))

    def no_nan(msg: mavlink.MAVLink_message) -> bool:
        return nan or all(v == v for v in vars(msg).values() if isinstance(v, float))

    return st.binary(min_size=cls.unpacker.size, max_size=cls.unpacker.size).map(build).filter(no_nan)


KEY = bytes(range(32))


@st.composite
def datagrams(draw) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=draw(u8), srcComponent=draw(u8))
    if draw(st.booleans()):  # signed by a sender with the key (or another: a bad signature)
        s = mav.signing
        s.secret_key, s.sign_outgoing = draw(st.sampled_from([KEY, bytes(32)])), True
        s.link_id, s.timestamp = draw(u8), draw(st.integers(1, 2**40))
    frames = draw(st.lists(_frames(mav), min_size=1, max_size=6))
    if draw(st.booleans()):  # a signed-flag frame or a MAVLink 1 frame somewhere: pymavlink's
        odd = bytearray(frames[0])
        odd[2] |= draw(st.sampled_from([mavlink.MAVLINK_IFLAG_SIGNED, 0x02]))
        frames.insert(draw(st.integers(0, len(frames))), bytes(odd))
    data = bytearray(b"".join(frames))
    how = draw(st.sampled_from(["valid", "truncated", "flipped", "garbage", "mixed"]))
    if how in ("truncated", "mixed"):
        data = data[: draw(st.integers(0, len(data)))]
    if how in ("flipped", "mixed") and data:
        for _ in range(draw(st.integers(1, 4))):
            data[draw(st.integers(0, len(data) - 1))] ^= 1 << draw(st.integers(0, 7))
    if how == "garbage":
        data = bytearray(draw(st.binary(max_size=20))) + data + bytearray(draw(st.binary(max_size=20)))
    return bytes(data)


def _seen(msgs: list) -> list:
    """Everything a message holds: its fields, its text and raw strings, its frame, its header's fields."""
    return [
        (m.get_type(), m.to_dict(), {k: v for k, v in vars(m).items() if k != "_header"}, bytes(m.get_msgbuf()),
         bytes(m._payload or b""), m._crc, m.get_srcSystem(), m.get_srcComponent(), m.get_seq(),
         m._header.incompat_flags, m._header.compat_flags, m._header.mlen, m.get_signed())
        for m in msgs
    ]  # fmt: skip


@settings(max_examples=1500, deadline=None)
@given(datagrams())
def test_the_fast_path_decodes_what_pymavlink_decodes(data) -> None:
    fast, slow = Codec(255, 0), Codec(255, 0)
    slow.fast = False
    assert _seen(fast.decode(data)) == _seen(slow.decode(data))
    assert fast.errors == slow.errors


@settings(max_examples=1000, deadline=None)
@given(st.lists(datagrams(), min_size=1, max_size=4), st.booleans())
def test_with_a_key_the_fast_path_takes_and_counts_what_the_slow_path_does(data, require) -> None:
    fast, slow = Codec(255, 0), Codec(255, 0)
    slow.fast = False
    for c in (fast, slow):
        c.sign(KEY, 0, 2**39)
        c.verifier.require = require
    for d in data:  # one after another: a stream's timestamp carries over to the next datagram
        assert _seen(fast.decode(d)) == _seen(slow.decode(d))
    assert fast.errors == slow.errors
    assert fast.verifier.counts == slow.verifier.counts and fast.verifier.streams == slow.verifier.streams


def test_signed_hot_frames_take_the_fast_path() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=156)
    mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = KEY, True, 2**39
    frames = [bytes(mav.adsb_vehicle_encode(i, 1, 2, 1, 3, 4, 5, 6, b"DRN00001", 14, 0, 0x1F, 0).pack(mav))
              for i in range(3)]  # fmt: skip
    codec = Codec(255, 0)
    codec.sign(KEY, 0, 2**39)
    good, at = codec._fast(b"".join(frames))
    assert at == sum(map(len, frames)) and [m._header.incompat_flags for m in good] == [1, 1, 1]
    assert [m.ICAO_address for m in codec.decode(b"".join(frames))] == [0, 1, 2]
    assert codec.verifier.counts["signed"] == 3


def test_the_fast_path_takes_the_hot_messages() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=156)
    frames = [bytes(mav.adsb_vehicle_encode(i, 1, 2, 1, 3, 4, 5, 6, b"DRN00001", 14, 0, 0x1F, 0).pack(mav))
              for i in range(5)]  # fmt: skip
    codec = Codec(255, 0)
    good, at = codec._fast(b"".join(frames))
    assert at == sum(map(len, frames)) and [m.ICAO_address for m in good] == list(range(5))
    good, at = codec._fast(frames[0] + b"\x00" + frames[1])  # garbage between: the rest is pymavlink's
    assert at == len(frames[0]) and len(codec.decode(frames[0] + b"\x00" + frames[1])) == 2


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_the_fast_encoder_gives_pymavlinks_frames(data) -> None:
    """The hot messages without strings and the commands are framed without pymavlink's pack: the same bytes."""
    fast, slow = Codec(data.draw(u8), data.draw(u8)), Codec(1, 1)
    slow.fast = False
    slow.mav.srcSystem, slow.mav.srcComponent = fast.mav.srcSystem, fast.mav.srcComponent
    fast.mav.seq = slow.mav.seq = data.draw(u8)
    f32 = st.floats(width=32, allow_nan=True, allow_infinity=True)
    msgs = st.one_of(
        st.builds(mavlink.MAVLink_global_position_int_message, u32, i32, i32, i32, i32, i16, i16, i16, u16),
        st.builds(mavlink.MAVLink_attitude_message, u32, f32, f32, f32, f32, f32, f32),
        st.builds(mavlink.MAVLink_heartbeat_message, u8, u8, u8, u32, u8, st.just(3)),
        st.builds(mavlink.MAVLink_timesync_message, st.integers(-(2**63), 2**63 - 1), st.integers(-(2**63), 2**63 - 1)),
        st.builds(mavlink.MAVLink_command_long_message, u8, u8, u16, u8, *[f32] * 7),
        st.builds(mavlink.MAVLink_command_int_message, u8, u8, u8, u16, u8, u8, *[f32] * 4, i32, i32, f32),
        *[any_message(t.cls, nan=True) for t in _ENCODE_FAST.values()],
    )  # fmt: skip
    for msg in data.draw(st.lists(msgs, min_size=1, max_size=5)):
        assert fast.encode(msg) == slow.encode(msg)
    assert fast.mav.seq == slow.mav.seq


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_a_message_framed_from_its_arguments_is_the_message_encoded(data) -> None:
    """``encode_args`` (the SITL's streams, no message object) gives ``encode``'s bytes and sequence."""
    system, component, seq = data.draw(u8), data.draw(u8), data.draw(u8)
    by_args, by_msg = Codec(system, component), Codec(system, component)
    by_args.mav.seq = by_msg.mav.seq = seq
    every = [any_message(mavlink.mavlink_map[i], nan=True) for i in (*_ENCODE_FAST, mavlink.MAVLINK_MSG_ID_VFR_HUD)]
    for msg in data.draw(st.lists(st.one_of(*every), min_size=1, max_size=5)):
        args = tuple(getattr(msg, f) for f in type(msg).fieldnames)
        assert by_args.encode_args(type(msg), args) == by_msg.encode(type(msg)(*args))
    assert by_args.mav.seq == by_msg.mav.seq


def test_arguments_without_the_extension_fields_take_the_constructors_defaults() -> None:
    by_args, by_msg = Codec(1, 1), Codec(1, 1)
    cls = mavlink.MAVLink_mission_current_message  # seq, then extensions (total, ...) defaulted
    assert by_args.encode_args(cls, (5,)) == by_msg.encode(cls(5))
