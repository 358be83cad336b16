"""One way to open any MAVLink link a user can name (UDP, TCP, serial)."""

from __future__ import annotations

from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.endpoint import Endpoint, EndpointError
from uamcas_mav.mavlink.peer import ANY_HEARTBEAT, PeerRule
from uamcas_mav.mavlink.stream import StreamLink
from uamcas_mav.mavlink.udp import Handler, UdpLink

Link = UdpLink | StreamLink


def open_link(
    endpoint: Endpoint,
    codec: Codec,
    handler: Handler,
    name: str,
    *,
    busy_wait_s: float = 0.0,
    peer_rule: PeerRule = ANY_HEARTBEAT,
) -> Link:
    """``busy_wait_s`` (UDP only, ``UdpLink``): poll for the next datagram this long after each instead of
    sleeping. ``peer_rule`` (udpin): what earns the peer (``mavlink/peer.py``); a byte stream has one peer."""
    if endpoint.kind in ("udpin", "udpout"):
        return UdpLink(endpoint, codec, handler, name, busy_wait_s=busy_wait_s, peer_rule=peer_rule)
    if busy_wait_s > 0:
        raise EndpointError(f"{endpoint}: busy-waiting is for UDP links")
    return StreamLink(endpoint, codec, handler, name)
