"""An asyncio UDP MAVLink link with an explicit peer.

``udpin`` binds and talks to the first address that sends to it (later senders are counted and
ignored: pymavlink's udpin answers everyone who ever wrote to it); ``udpout`` sends to a fixed
address from an ephemeral port and accepts replies only from there.
"""

from __future__ import annotations

import asyncio
import logging
from collections import Counter
from collections.abc import Callable

from uamcas_mav.mavlink.codec import Codec, MAVLinkMessage
from uamcas_mav.mavlink.endpoint import Endpoint, EndpointError

Handler = Callable[[MAVLinkMessage, "UdpLink"], None]
_log = logging.getLogger(__name__)


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, link: UdpLink) -> None:
        self._link = link

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self._link._received(data, addr)

    def error_received(self, exc: Exception) -> None:  # e.g. ICMP port unreachable: peer not up yet
        self._link.stats["send_errors"] += 1


class UdpLink:
    """``async with UdpLink(endpoint, codec, handler, name) as link: link.send(msg)``."""

    def __init__(self, endpoint: Endpoint, codec: Codec, handler: Handler, name: str) -> None:
        if endpoint.kind not in ("udpin", "udpout"):
            raise EndpointError(f"{endpoint}: only UDP links are supported here")
        self.endpoint = endpoint
        self.codec = codec
        self.name = name
        self._handler = handler
        self._transport: asyncio.DatagramTransport | None = None
        self.peer: tuple[str, int] | None = (endpoint.host, endpoint.port) if endpoint.kind == "udpout" else None
        self.stats: Counter[str] = Counter()
        self.systems_seen: set[tuple[int, int]] = set()  # (system, component) heard on this link

    async def __aenter__(self) -> UdpLink:
        loop = asyncio.get_running_loop()
        if self.endpoint.kind == "udpin":
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Protocol(self), local_addr=(self.endpoint.host, self.endpoint.port)
            )
        else:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Protocol(self), remote_addr=(self.endpoint.host, self.endpoint.port)
            )
        self._transport = transport
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    @property
    def local_port(self) -> int:
        assert self._transport is not None
        return int(self._transport.get_extra_info("sockname")[1])

    def send_bytes(self, data: bytes) -> None:
        if self._transport is None or self.peer is None:
            self.stats["no_peer"] += 1
            return
        if self.endpoint.kind == "udpout":
            self._transport.sendto(data)  # connected socket
        else:
            self._transport.sendto(data, self.peer)
        self.stats["tx"] += 1

    def send(self, msg: MAVLinkMessage) -> None:
        self.send_bytes(self.codec.encode(msg))

    def _received(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.peer is None:
            self.peer = addr  # udpin: the first sender becomes the peer
        elif addr != self.peer:
            self.stats["foreign_peer"] += 1
            return
        self.stats["rx_datagrams"] += 1
        for msg in self.codec.decode(data):
            self.stats["rx"] += 1
            self.systems_seen.add((msg.get_srcSystem(), msg.get_srcComponent()))
            try:
                self._handler(msg, self)
            except Exception:  # a bad message must never take the link down: count and log it
                self.stats["handler_errors"] += 1
                _log.exception("%s: error handling %s", self.name, msg.get_type())
