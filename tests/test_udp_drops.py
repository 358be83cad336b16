"""The kernel's drop counters read for a socket by its port (the daemon's link) and for every UDP socket of
this process (an encounter script's MAVSDK link, whose port it never learns)."""

from __future__ import annotations

import socket

from uamcas_mav.mavlink.udp import own_udp_drops, port_kernel_drops


def test_a_full_socket_s_drops_are_counted_by_port_and_as_this_process_s() -> None:
    before = own_udp_drops()
    assert before is not None
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # the kernel's minimum: a few datagrams
        rx.bind(("127.0.0.1", 0))
        for _ in range(200):
            tx.sendto(b"x" * 100, rx.getsockname())
        dropped = port_kernel_drops(rx.getsockname()[1])
        assert dropped is not None and dropped > 150
        assert own_udp_drops() == before + dropped
    assert own_udp_drops() == before  # a closed socket's counter goes with it
