"""A burst of datagrams ends after MAX_BURST of them, or, for a free-running daemon's link, after
MAX_BURST_S of reading: a daemon starved of the processor still steps (and sends PX4 its OFFBOARD
setpoints) while it falls behind a stream, instead of once every MAX_BURST datagrams."""

from __future__ import annotations

import asyncio
import socket
import time

from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.endpoint import parse_endpoint
from uamcas_mav.mavlink.udp import MAX_BURST_S, UdpLink
from uamcas_mav.runner.processes import free_udp_port


def _bursts(burst_s: float | None, datagrams: int = 100, handling_s: float = 0.002) -> tuple[list[int], int]:
    """``datagrams`` waiting at once, each taking ``handling_s`` to handle: the messages each burst held,
    and the bursts the link counted as cut."""
    port = free_udp_port()
    handled: list[int] = [0]
    bursts: list[int] = []

    def slow(_msg: object, _link: object) -> None:
        time.sleep(handling_s)  # a process starved of the processor
        handled[0] += 1

    async def main() -> int:
        link = UdpLink(parse_endpoint(f"udpin:127.0.0.1:{port}"), Codec(1, 196), slow, "master")
        link.burst_s = burst_s
        link.on_burst = lambda: bursts.append(handled[0] - sum(bursts))
        async with link:
            hb = Codec(1, 1).encode(Codec(1, 1).mav.heartbeat_encode(2, 3, 0, 0, 4))
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
                for _ in range(datagrams):
                    tx.sendto(hb, ("127.0.0.1", port))
            deadline = time.monotonic() + 10.0
            while handled[0] < datagrams and time.monotonic() < deadline:
                await asyncio.sleep(0.01)
            return link.stats["bursts_cut"]

    cut = asyncio.run(main())
    return bursts, cut


def test_a_slow_burst_ends_after_its_time_and_the_rest_follows_in_the_next() -> None:
    bursts, cut = _bursts(MAX_BURST_S)
    assert sum(bursts) == 100  # nothing lost: the rest waited on the socket
    assert len(bursts) >= 4 and max(bursts) <= MAX_BURST_S / 0.002 + 2, bursts  # ~10 a burst, not 100
    assert cut == len(bursts) - 1 or cut == len(bursts), (cut, bursts)  # the last may end by itself


def test_without_a_time_bound_one_burst_holds_them_all() -> None:
    bursts, cut = _bursts(None)
    assert bursts == [100] and cut == 0
