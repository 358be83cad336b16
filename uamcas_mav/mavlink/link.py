"""One way to open any MAVLink link a user can name (UDP, TCP, serial)."""

from __future__ import annotations

from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.endpoint import Endpoint, EndpointError
from uamcas_mav.mavlink.stream import StreamLink
from uamcas_mav.mavlink.udp import Handler, UdpLink

Link = UdpLink | StreamLink


def open_link(endpoint: Endpoint, codec: Codec, handler: Handler, name: str, *, busy_wait_s: float = 0.0) -> Link:
    """``busy_wait_s`` (UDP only, ``UdpLink``): poll for the next datagram this long after each instead of sleeping."""
    if endpoint.kind in ("udpin", "udpout"):
        return UdpLink(endpoint, codec, handler, name, busy_wait_s=busy_wait_s)
    if busy_wait_s > 0:
        raise EndpointError(f"{endpoint}: busy-waiting is for UDP links")
    return StreamLink(endpoint, codec, handler, name)
