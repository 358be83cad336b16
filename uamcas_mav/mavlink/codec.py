"""pymavlink's generated MAVLink class as a sans-IO codec, one UDP datagram at a time.

pymavlink's parser keeps framing state across calls: one short garbage datagram made it swallow
the next frames. A UDP datagram carries whole frames, so each datagram is parsed from a clean
state and whatever it leaves unparsed is counted, never carried into the next one.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.mavlink.signing import Signing, Verifier, timestamp_of

MAVLinkMessage = mavlink.MAVLink_message
#: A frame decoded as a row, not a message (``Codec.decode``'s ``rows``): (message id, source system,
#: source component, the payload's values in wire order with strings as their raw bytes, the frame's
#: bytes). A consumer that takes thousands a second of one message (the daemon's ADSB_VEHICLE) reads
#: the values it needs without a pymavlink object, which costs as much as the rest of a datagram's path.
Row = tuple[int, int, int, tuple[Any, ...], bytes]
NO_ROWS: frozenset[int] = frozenset()

#: decoded straight from the datagram (``_fast``): the messages a companion receives by the thousand
#: (ATTITUDE: the 10 Hz stream that comes with the position), and the 1 Hz states an autopilot sends
#: with them: a frame off this path hands the rest of its datagram, the lockstep's TIMESYNC included,
#: to pymavlink's parser (a 1 Hz step's datagram of seven frames: 62 us against 26, warm)
FAST_IDS = (
    mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink.MAVLINK_MSG_ID_ATTITUDE,
    mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    mavlink.MAVLINK_MSG_ID_TIMESYNC,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT,
)


class _FastType:
    """What decoding one message type needs, looked up once: its class, CRC_EXTRA, payload unpacker,
    the order from wire to constructor arguments, which of those are strings."""

    __slots__ = ("cls", "crc_extra", "fields", "from_args", "msgid", "order", "pack", "size", "strings", "template",
                 "unpack")  # fmt: skip

    def __init__(self, cls: type[MAVLinkMessage]) -> None:
        wire = cls.unpacker.unpack(bytes(cls.unpacker.size))
        assert len(wire) == len(cls.ordered_fieldnames), cls.msgname  # no numeric array: one value a field
        self.cls = cls
        self.crc_extra = bytes([cls.crc_extra])
        self.unpack = cls.unpacker.unpack
        self.size = cls.unpacker.size
        self.order = tuple(cls.orders)
        self.strings = tuple(i for i, j in enumerate(self.order) if isinstance(wire[j], bytes))
        self.pack = cls.unpacker.pack
        self.fields = tuple(cls.ordered_fieldnames)  # wire order
        self.from_args = tuple(self.order.index(k) for k in range(len(self.order)))  # wire k: argument j
        self.msgid = cls.id.to_bytes(3, "little")
        # Without strings a constructor only stores its arguments: a decoded message is then a copy of
        # the attributes of one built once, with the fields set from the wire (no constructor call).
        self.template = None if self.strings else dict(cls(*(wire[j] for j in self.order)).__dict__)

    def frame(self, msg: MAVLinkMessage, tx: mavlink.MAVLink) -> bytes:
        """pymavlink's unsigned MAVLink 2 ``pack`` of a message without string fields, without its
        header objects and its CRC in Python (the SITL and the lockstep's answers encode a few a step)."""
        payload = self.pack(*[getattr(msg, f) for f in self.fields])
        return frame_v2(payload, tx.seq, tx.srcSystem, tx.srcComponent, self.msgid, self.crc_extra)

    def frame_args(self, args: tuple, tx: mavlink.MAVLink) -> bytes:
        """``frame`` of the message these constructor arguments would build, without building it."""
        payload = self.pack(*[args[j] for j in self.from_args])
        return frame_v2(payload, tx.seq, tx.srcSystem, tx.srcComponent, self.msgid, self.crc_extra)


def frame_v2(payload: bytes, seq: int, system: int, component: int, msgid: bytes, crc_extra: bytes) -> bytes:
    """One unsigned MAVLink 2 frame, as pymavlink packs it: trailing zeros of the payload stripped (one
    byte kept), the X.25 CRC over the header after the start byte, the payload and CRC_EXTRA."""
    payload = payload.rstrip(b"\0") or b"\0"
    head = bytes((len(payload), 0, 0, seq, system, component)) + msgid
    return b"\xfd" + head + payload + mcrf4xx(head + payload + crc_extra, 0xFFFF).to_bytes(2, "little")


_FAST = {i: _FastType(mavlink.mavlink_map[i]) for i in FAST_IDS}
#: encoded without pymavlink's ``pack`` (``_FastType.frame``): the hot ones and the daemon's commands,
#: whose encoding sits between a decision and its DO_SET_MODE on the wire
_ENCODE_FAST = {
    **{i: t for i, t in _FAST.items() if not t.strings},
    **{
        i: _FastType(mavlink.mavlink_map[i])
        for i in (mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_COMMAND_INT)
    },
}
_Header = mavlink.MAVLink_header
_new = object.__new__
_ZEROS = tuple(bytes(k) for k in range(256))  # the zero bytes a stripped payload is padded back with
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_SIGNED_TAIL = 2 + mavlink.MAVLINK_SIGNATURE_BLOCK_LEN  # CRC and signature after a signed frame's payload


class Codec:
    def __init__(self, system: int, component: int) -> None:
        self._tx = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
        self._rx = mavlink.MAVLink(None)
        self._rx.robust_parsing = True
        self._stream = mavlink.MAVLink(None)
        self._stream.robust_parsing = True
        self.errors: Counter[str] = Counter()
        self.fast = True  # the fast path for the hot messages (False: pymavlink for everything)
        self.verifier: Verifier | None = None  # with a signing key: which incoming frames to take

    def sign(self, key: bytes, link_id: int, timestamp: int) -> None:
        """Sign every frame sent from now on (pymavlink signs outgoing frames correctly) and check every
        frame received (``Verifier``, not pymavlink's check). ``timestamp``: the local clock's, in the
        protocol's units (``signing.timestamp_of``)."""
        s = self._tx.signing
        s.secret_key, s.link_id, s.sign_outgoing = key, link_id, True
        s.timestamp = max(s.timestamp, timestamp)
        if self.verifier is None:
            self.verifier = Verifier(key)
        self.verifier.advance(timestamp)

    def use_signing(self, signing: Signing, link_id: int, unix_s: float) -> None:
        """A program's signing options on this codec: ``sign`` with the key at the local clock's time, and
        unsigned frames dropped if the options require signatures."""
        self.sign(signing.key, link_id, timestamp_of(unix_s))
        assert self.verifier is not None
        self.verifier.require = signing.require

    def tick(self, timestamp: int) -> None:
        """The local clock moved: the timestamps sent and the oldest new stream accepted follow it."""
        if self.verifier is not None:
            self._tx.signing.timestamp = max(self._tx.signing.timestamp, timestamp)
            self.verifier.advance(timestamp)

    @property
    def signing(self) -> bool:
        return bool(self._tx.signing.sign_outgoing)

    @property
    def mav(self) -> mavlink.MAVLink:
        """The pymavlink object whose ``*_encode`` methods build messages from this sender."""
        return self._tx

    @property
    def system(self) -> int:
        return self._tx.srcSystem

    @property
    def component(self) -> int:
        return self._tx.srcComponent

    def encode(self, msg: MAVLinkMessage) -> bytes:
        tx = self._tx
        ft = _ENCODE_FAST.get(msg.id)
        if ft is None or tx.signing.sign_outgoing or type(msg) is not ft.cls or not self.fast:
            buf = bytes(msg.pack(tx))
        else:
            buf = ft.frame(msg, tx)
        tx.seq = (tx.seq + 1) % 256
        return buf

    def encode_args(self, cls: type[MAVLinkMessage], args: tuple) -> bytes:
        """``encode(cls(*args))``, the message not built where ``encode`` would not pack it with pymavlink
        (the SITL's two 10 Hz streams: object and ``pack`` were a third of its telemetry's time)."""
        tx = self._tx
        ft = _ENCODE_FAST.get(cls.id)
        if ft is None or tx.signing.sign_outgoing or ft.cls is not cls or not self.fast or len(args) != len(ft.order):
            return self.encode(cls(*args))  # (fewer arguments: extension fields a newer dialect added, defaulted)
        buf = ft.frame_args(args, tx)
        tx.seq = (tx.seq + 1) % 256
        return buf

    def decode(self, datagram: bytes, rows: frozenset[int] = NO_ROWS) -> list[Any]:
        """Every whole frame of the datagram. The hot messages come off a fast path while the datagram
        goes well (whole MAVLink 2 frames with a good CRC, signed or not); from the first frame that is
        anything else, pymavlink parses the rest — from a frame boundary, so exactly as it would have
        parsed the whole datagram (``tests/test_codec_fast.py``). A fast-path frame of a message id in
        ``rows`` comes as a ``Row`` (plain tuple), in its place among the messages; not with a key
        (every frame's signature is checked on its message)."""
        if self.verifier is not None:
            rows = NO_ROWS
        good, at = self._fast(datagram, rows) if self.fast else ([], 0)
        if at == len(datagram):
            return self._verified(good)
        rx = self._rx
        rx.buf = bytearray()
        rx.buf_index = 0
        rx.expected_length = mavlink.HEADER_LEN_V1 + 2
        rx.have_prefix_error = False
        good += self._parse(rx, datagram[at:] if at else datagram)
        if rx.buf_len() > 0:
            self.errors["truncated"] += 1
        return self._verified(good)

    def _verified(self, msgs: list[MAVLinkMessage]) -> list[MAVLinkMessage]:
        """With a key, only the frames the verifier takes, each judged on its bytes as received.

        What we send then carries at least the newest verified timestamp, as ArduPilot does with its
        own: a peer whose clock runs ahead of ours (a SITL at 20x moves its signing clock with its GPS
        time) refuses a new stream more than a minute behind its clock, and would refuse ours for good."""
        v = self.verifier
        if v is None or not msgs:
            return msgs
        taken = [m for m in msgs if v.accept(bytes(m.get_msgbuf()))]
        if taken and v.timestamp > self._tx.signing.timestamp:
            self._tx.signing.timestamp = v.timestamp
        return taken

    def _fast(self, data: bytes, rows: frozenset[int] = NO_ROWS) -> tuple[list[Any], int]:
        """The leading run of well-formed hot frames, decoded as pymavlink's ``decode`` would (a signed
        one as pymavlink decodes it without a key: the signature is ``Verifier``'s to check, after);
        and where that run ends."""
        out: list[Any] = []
        at, n = 0, len(data)
        while at + 12 <= n and data[at] == 0xFD and data[at + 2] <= _SIGNED:  # MAVLink 2, no flag but signed
            mlen, signed = data[at + 1], data[at + 2]
            crc_at = at + 10 + mlen
            end = crc_at + (_SIGNED_TAIL if signed else 2)
            ft = _FAST.get(data[at + 7] | data[at + 8] << 8 | data[at + 9] << 16)
            if ft is None or end > n:
                break
            crc = data[crc_at] | data[crc_at + 1] << 8
            if mcrf4xx(data[at + 1 : crc_at] + ft.crc_extra, 0xFFFF) != crc:
                break
            payload = data[at + 10 : crc_at]
            wire = ft.unpack(payload + _ZEROS[ft.size - mlen] if mlen < ft.size else payload[: ft.size])
            if rows and ft.cls.id in rows:
                out.append((ft.cls.id, data[at + 5], data[at + 6], wire, bytes(data[at:end])))
                at = end
                continue
            msgbuf = bytearray(data) if at == 0 and end == n else bytearray(data[at:end])
            header = _Header(ft.cls.id, signed, data[at + 3], mlen, *data[at + 4 : at + 7])
            tail = crc_at - end  # pymavlink's _payload: from byte 6 to the CRC
            if ft.template is not None:
                m = _new(ft.cls)
                d = m.__dict__
                d.update(ft.template)
                d.update(zip(ft.fields, wire, strict=True))
                d["_header"], d["_msgbuf"], d["_payload"], d["_crc"] = header, msgbuf, msgbuf[6:tail], crc
            else:
                args = [wire[j] for j in ft.order]
                for i in ft.strings:
                    args[i] = args[i].rstrip(b"\x00")
                m = ft.cls(*args)
                m._header, m._msgbuf, m._payload, m._crc = header, msgbuf, msgbuf[6:tail], crc
            out.append(m)
            at = end
        return out, at

    def decode_stream(self, chunk: bytes) -> list[MAVLinkMessage]:
        """A byte stream (TCP, serial): frames may span reads, so here the framing state is kept."""
        return self._verified(self._parse(self._stream, chunk))

    def _parse(self, parser: mavlink.MAVLink, data: bytes) -> list[MAVLinkMessage]:
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some malformed input even in robust mode
            self.errors["malformed"] += 1
            return []
        good = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.errors["bad_data"] += 1
            else:
                good.append(m)
        return good
