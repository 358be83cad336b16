"""One way to open any MAVLink link a user can name (UDP, TCP, serial)."""

from __future__ import annotations

from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.endpoint import Endpoint
from uamcas_mav.mavlink.stream import StreamLink
from uamcas_mav.mavlink.udp import Handler, UdpLink

Link = UdpLink | StreamLink


def open_link(endpoint: Endpoint, codec: Codec, handler: Handler, name: str) -> Link:
    if endpoint.kind in ("udpin", "udpout"):
        return UdpLink(endpoint, codec, handler, name)
    return StreamLink(endpoint, codec, handler, name)
