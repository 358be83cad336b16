"""Hostile MAVLink frames, for fuzzing what parses them (the daemon, the SITL): mutations of well-formed
frames of every message id the target parses. Deterministic: the same seed, the same frames.

Kinds (each frame is one of them, drawn evenly):

- ``random_fields``: a well-formed frame (good CRC) whose payload is random bytes: any value in
  every field, NaN and infinities among the floats, any target ids;
- ``extreme``: well-formed, every float field NaN, +inf, -inf or +-3.4e38, every integer at its
  minimum or maximum;
- ``bitflip``: a well-formed frame with 1 to 4 bits flipped anywhere (the CRC then fails, or, in
  the header, the frame becomes another message or a length that does not fit);
- ``truncated``: a well-formed frame cut short; ``extended``: one with bytes added after it, or its
  length byte changed;
- ``garbage``: random bytes, half of them starting with MAVLink 2's start byte;
- ``bad_signature``: a well-formed frame flagged signed, with a link id, timestamp and signature
  that no key made.

Used by ``tests/test_fuzz.py`` (50,000 frames into the daemon and the SITL) and
``bench/bench_fuzz.py`` (the million).
"""

from __future__ import annotations

import random
import struct
from collections.abc import Iterator, Sequence

from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.mavlink.codec import frame_v2

KINDS = ("random_fields", "extreme", "bitflip", "truncated", "extended", "garbage", "bad_signature")

#: what the daemon parses from its autopilot link (uamcas_mav/daemon, uamcas_mav/mavlink)
DAEMON_PARSES = (
    "HEARTBEAT", "GLOBAL_POSITION_INT", "ADSB_VEHICLE", "ATTITUDE", "SYS_STATUS", "EXTENDED_SYS_STATE",
    "COMMAND_ACK", "MISSION_ACK", "MISSION_COUNT", "MISSION_CURRENT", "MISSION_ITEM_INT",
    "MISSION_ITEM_REACHED", "MISSION_REQUEST", "MISSION_REQUEST_INT", "PARAM_VALUE", "TIMESYNC", "STATUSTEXT",
)  # fmt: skip
#: what the built-in SITL parses from a ground station or companion (sim_vehicles)
SITL_PARSES = (
    "HEARTBEAT", "COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_POSITION_TARGET_GLOBAL_INT",
    "MISSION_COUNT", "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_REQUEST", "MISSION_REQUEST_INT",
    "MISSION_REQUEST_LIST", "MISSION_ACK", "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT", "PARAM_REQUEST_LIST",
    "PARAM_REQUEST_READ", "PARAM_SET", "REQUEST_DATA_STREAM", "TIMESYNC",
)  # fmt: skip

_FLOATS = (float("nan"), float("inf"), float("-inf"), 3.4e38, -3.4e38)
_INT_RANGE = {
    "int8_t": (-(2**7), 2**7 - 1), "uint8_t": (0, 2**8 - 1), "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1), "int32_t": (-(2**31), 2**31 - 1), "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1), "uint64_t": (0, 2**64 - 1),
}  # fmt: skip
_PACK = {"float": "f", "double": "d", "char": "s", "int8_t": "b", "uint8_t": "B", "int16_t": "h",
         "uint16_t": "H", "int32_t": "i", "uint32_t": "I", "int64_t": "q", "uint64_t": "Q"}  # fmt: skip


class _Type:
    """A message's wire layout (fields in wire order) and how to fill it."""

    def __init__(self, name: str) -> None:
        cls = getattr(mavlink, f"MAVLink_{name.lower()}_message")
        self.msgid = cls.id.to_bytes(3, "little")
        self.crc_extra = bytes([cls.crc_extra])
        types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
        lengths = dict(zip(cls.fieldnames, cls.array_lengths, strict=True))
        self.fields = [(types[f], lengths[f]) for f in cls.ordered_fieldnames]
        fmt = "<" + "".join(f"{n or 1}{_PACK[t]}" if t == "char" else f"{n or ''}{_PACK[t]}" for t, n in self.fields)
        self.struct = struct.Struct(fmt)

    def extreme(self, rng: random.Random) -> bytes:
        values: list[object] = []
        for t, n in self.fields:
            if t == "char":
                values.append(bytes(rng.randrange(256) for _ in range(n or 1)))
                continue
            for _ in range(n or 1):
                values.append(rng.choice(_FLOATS) if t in ("float", "double") else rng.choice(_INT_RANGE[t]))
        return self.struct.pack(*values)


class Hostile:
    """``frames(n)``: n hostile frames (kind, bytes) claiming to come from ``system``:``component``.

    ``well_formed_from``: another sender for the frames that stay well-formed (``random_fields``,
    ``extreme``, ``bad_signature``, and ``extended``, whose frame is whole before what follows it).
    On an unsigned link a well-formed frame from the autopilot's own address and ids *is* the
    autopilot to whoever reads it (only signing tells them apart): with it, the fuzz shows what a
    reader does with another component's frames beside the autopilot's broken ones, and the flight
    afterwards can be judged."""

    def __init__(
        self,
        names: Sequence[str],
        *,
        system: int = 1,
        component: int = 1,
        seed: int = 0,
        well_formed_from: tuple[int, int] | None = None,
    ) -> None:
        self.types = [_Type(n) for n in names]
        self.system, self.component = system, component
        self.well_formed_from = well_formed_from
        self.rng = random.Random(seed)
        self.seq = 0

    def _frame(self, t: _Type, payload: bytes, source: tuple[int, int] | None = None) -> bytes:
        self.seq = (self.seq + 1) % 256
        system, component = source or (self.system, self.component)
        return frame_v2(payload, self.seq, system, component, t.msgid, t.crc_extra)

    def frame(self, kind: str) -> bytes:
        rng = self.rng
        t = rng.choice(self.types)
        if kind == "garbage":
            junk = rng.randbytes(rng.randrange(1, 280))
            return b"\xfd" + junk if rng.random() < 0.5 else junk
        other = self.well_formed_from
        if kind == "extreme":
            return self._frame(t, t.extreme(rng), other)
        keeps_form = kind in ("random_fields", "bad_signature", "extended")  # extended: a whole frame and more
        good = self._frame(t, rng.randbytes(t.struct.size), other if keeps_form else None)
        if kind == "random_fields":
            return good
        if kind == "bitflip":
            b = bytearray(good)
            for _ in range(rng.randrange(1, 5)):
                b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
            return bytes(b)
        if kind == "truncated":
            return good[: rng.randrange(1, len(good))]
        if kind == "extended":
            if rng.random() < 0.5:
                return good + rng.randbytes(rng.randrange(1, 40))
            b = bytearray(good)
            b[1] = (b[1] + rng.randrange(1, 255)) % 256
            return bytes(b)
        if kind == "bad_signature":  # a good CRC over the signed flag; link id, timestamp, signature: nobody's
            head = bytearray(good[1:10])
            head[1] = mavlink.MAVLINK_IFLAG_SIGNED
            body = bytes(head) + good[10:-2]
            return b"\xfd" + body + mcrf4xx(body + t.crc_extra, 0xFFFF).to_bytes(2, "little") + rng.randbytes(13)
        raise ValueError(f"unknown kind {kind!r} (one of {', '.join(KINDS)})")

    def frames(self, n: int) -> Iterator[tuple[str, bytes]]:
        for i in range(n):
            kind = KINDS[i % len(KINDS)]
            yield kind, self.frame(kind)
