"""Many MAVLink 2 frames of one message type at once: numpy fills the payloads, headers and CRCs of a
whole batch (the SITL's ADSB_VEHICLE reports, a thousand a sweep) instead of one pymavlink object,
one ``struct.pack`` and one CRC loop per frame.

The frames are byte for byte what pymavlink's ``pack`` gives (``tests/test_batch_encoder.py``):
the payload in wire order, trailing zero bytes stripped (MAVLink 2, at least one byte kept), the
X.25 CRC over the header after the start byte, the payload and the message's CRC_EXTRA, sequence
numbers running on from the sender's. Unsigned only: a sender that signs encodes one frame at a time.
"""

from __future__ import annotations

import re
from collections.abc import Iterator

import numpy as np
from fastcrc.crc16 import mcrf4xx
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.mavlink.codec import frame_v2

_STX_V2 = 0xFD
_NUMPY_FRAMES_FROM = 64  # frames per batch from which numpy builds the frames (below: bytes, frame by frame)
_NUMPY_CRC_FROM = 768  # frames per batch from which the column-wise CRC is the faster (about equal at 1,000)
_HEADER = 10  # STX, len, incompat, compat, seq, sysid, compid, msgid x 3
_STRUCT_TO_NUMPY = {"B": "u1", "b": "i1", "H": "<u2", "h": "<i2", "I": "<u4", "i": "<i4", "Q": "<u8", "q": "<i8",
                    "f": "<f4", "d": "<f8", "c": "u1", "s": "u1"}  # fmt: skip


def _crc_table() -> NDArray[np.uint16]:
    """CRC-16/MCRF4XX (MAVLink's X.25) one byte at a time: crc = (crc >> 8) ^ T[(crc ^ byte) & 0xFF]."""
    table = np.zeros(256, np.uint16)
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0x8408 if c & 1 else c >> 1
        table[i] = c
    return table


_CRC = _crc_table()


def payload_dtype(msg_class: type[mavlink.MAVLink_message]) -> np.dtype:
    """A structured dtype laid out as the message's wire payload, fields in wire order (arrays and
    strings as byte vectors)."""
    fmt = msg_class.unpacker.format.lstrip("<")
    tokens = re.findall(r"(\d*)([a-zA-Z])", fmt)
    fields = []
    for name, (count, code) in zip(msg_class.ordered_fieldnames, tokens, strict=True):
        n = int(count or 1)
        fields.append((name, _STRUCT_TO_NUMPY[code], (n,)) if n > 1 else (name, _STRUCT_TO_NUMPY[code]))
    dtype = np.dtype(fields)
    assert dtype.itemsize == msg_class.unpacker.size, (msg_class.msgname, dtype.itemsize)
    return dtype


class FrameBatch:
    """Frames of one message type from one sender (``codec_mav``: a pymavlink ``MAVLink`` whose
    ``srcSystem``, ``srcComponent`` and ``seq`` are used, the sequence advanced past the batch)."""

    def __init__(self, msg_class: type[mavlink.MAVLink_message]) -> None:
        self.msg_class = msg_class
        self.dtype = payload_dtype(msg_class)
        self.size = self.dtype.itemsize
        self._msgid = msg_class.id
        self._crc_extra = msg_class.crc_extra

    def empty(self, n: int) -> NDArray[np.void]:
        """A zeroed payload array to fill, field by field (``payloads["lat"] = ...``)."""
        return np.zeros(n, self.dtype)

    def encode(self, payloads: NDArray[np.void], mav: mavlink.MAVLink) -> tuple[bytes, NDArray[np.int64]]:
        """All frames, concatenated, and the offset where each ends (for packing into datagrams)."""
        if mav.signing.sign_outgoing:
            raise ValueError("signed frames are encoded one at a time (the signature covers each frame)")
        n = payloads.shape[0]
        if n == 0:
            return b"", np.zeros(0, np.int64)
        if n < _NUMPY_FRAMES_FROM:  # a sweep of ten: the fixed cost of a dozen array operations dominates
            return self.encode_rows(payloads.tobytes(), mav)
        body = payloads.view(np.uint8).reshape(n, self.size)
        # MAVLink 2 strips trailing zero bytes of the payload (keeping at least one)
        nonzero = body != 0
        plen = np.where(nonzero.any(axis=1), self.size - np.argmax(nonzero[:, ::-1], axis=1), 1).astype(np.int64)
        width = _HEADER + self.size + 2
        frames = np.zeros((n, width), np.uint8)
        frames[:, 0] = _STX_V2
        frames[:, 1] = plen
        frames[:, 4] = (mav.seq + np.arange(n)) % 256
        frames[:, 5] = mav.srcSystem
        frames[:, 6] = mav.srcComponent
        frames[:, 7:10] = np.frombuffer(self._msgid.to_bytes(3, "little"), np.uint8)
        frames[:, _HEADER : _HEADER + self.size] = body
        rows = np.arange(n)
        end = _HEADER + plen  # where each frame's payload ends: its CRC_EXTRA goes there for the CRC
        frames[rows, end] = self._crc_extra
        if n < _NUMPY_CRC_FROM:  # a few frames: one C call each beats a loop of array operations
            crc = np.array([mcrf4xx(frames[i, 1 : end[i] + 1].tobytes(), 0xFFFF) for i in range(n)], np.uint16)
        else:  # many: byte column by byte column over all frames at once
            crc = np.full(n, 0xFFFF, np.uint16)
            for col in range(1, _HEADER + self.size + 1):  # over header-after-STX, payload, CRC_EXTRA
                step = (crc >> 8) ^ _CRC[(crc ^ frames[:, col]) & 0xFF]
                crc = np.where(col <= end, step, crc) if col > _HEADER else step
        frames[rows, end] = crc & 0xFF
        frames[rows, end + 1] = crc >> 8
        mav.seq = int((mav.seq + n) % 256)
        keep = np.arange(width) < (end + 2)[:, None]
        return frames[keep].tobytes(), np.cumsum(end + 2)

    def encode_rows(self, rows: bytes, mav: mavlink.MAVLink) -> tuple[bytes, NDArray[np.int64]]:
        """``encode`` of payloads already packed back to back in wire layout (a few, frame by frame)."""
        if mav.signing.sign_outgoing:
            raise ValueError("signed frames are encoded one at a time (the signature covers each frame)")
        n = len(rows) // self.size
        size, msgid, extra = self.size, self._msgid.to_bytes(3, "little"), bytes((self._crc_extra,))
        frames = [frame_v2(rows[i * size : (i + 1) * size], (mav.seq + i) % 256, mav.srcSystem, mav.srcComponent,
                           msgid, extra) for i in range(n)]  # fmt: skip
        mav.seq = (mav.seq + n) % 256
        return b"".join(frames), np.cumsum([len(f) for f in frames])


def datagrams(blob: bytes, ends: NDArray[np.int64], max_bytes: int = 1400) -> Iterator[bytes]:
    """Whole frames packed into datagrams of at most ``max_bytes`` (a frame longer than that alone):
    as few datagrams as a path MTU of 1,500 bytes allows."""
    start = 0
    while start < len(blob):
        last = int(np.searchsorted(ends, start + max_bytes, side="right")) - 1  # the last frame that fits
        if last < 0 or ends[last] <= start:  # none fits: the next frame on its own
            last = int(np.searchsorted(ends, start, side="right"))
        stop = int(ends[last])
        yield blob[start:stop]
        start = stop
