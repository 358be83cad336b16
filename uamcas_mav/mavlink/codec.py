"""pymavlink's generated MAVLink class as a sans-IO codec, one UDP datagram at a time.

pymavlink's parser keeps framing state across calls: one short garbage datagram made it swallow
the next frames. A UDP datagram carries whole frames, so each datagram is parsed from a clean
state and whatever it leaves unparsed is counted, never carried into the next one.
"""

from __future__ import annotations

from collections import Counter

from pymavlink.dialects.v20 import ardupilotmega as mavlink

MAVLinkMessage = mavlink.MAVLink_message


class Codec:
    def __init__(self, system: int, component: int) -> None:
        self._tx = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
        self._rx = mavlink.MAVLink(None)
        self._rx.robust_parsing = True
        self._stream = mavlink.MAVLink(None)
        self._stream.robust_parsing = True
        self.errors: Counter[str] = Counter()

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
        buf = bytes(msg.pack(self._tx))
        self._tx.seq = (self._tx.seq + 1) % 256
        return buf

    def decode(self, datagram: bytes) -> list[MAVLinkMessage]:
        rx = self._rx
        rx.buf = bytearray()
        rx.buf_index = 0
        rx.expected_length = mavlink.HEADER_LEN_V1 + 2
        rx.have_prefix_error = False
        good = self._parse(rx, datagram)
        if rx.buf_len() > 0:
            self.errors["truncated"] += 1
        return good

    def decode_stream(self, chunk: bytes) -> list[MAVLinkMessage]:
        """A byte stream (TCP, serial): frames may span reads, so here the framing state is kept."""
        return self._parse(self._stream, chunk)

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
