"""An asyncio UDP MAVLink link with an explicit peer.

``udpin`` binds and talks to the address that earns the peer: the first to send a frame its
``PeerRule`` takes (``mavlink/peer.py``; the daemon's: an autopilot HEARTBEAT, verified with a key).
Until then every datagram is judged, refused and counted by reason; after it, other senders are
counted and ignored (pymavlink's udpin answers everyone who ever wrote to it). ``release_peer`` opens
the contest again (the daemon's link lost: an autopilot that reboots comes back from a new port).
``udpout`` sends to a fixed address from an ephemeral port and accepts replies only from there.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import socket
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.mavlink.codec import NO_ROWS, Codec, MAVLinkMessage, Row
from uamcas_mav.mavlink.endpoint import Endpoint, EndpointError
from uamcas_mav.mavlink.peer import ANY_HEARTBEAT, PeerGate, PeerRule

Handler = Callable[[MAVLinkMessage, "UdpLink"], None]
RowHandler = Callable[[Row, Any], None]
Tap = Callable[[bytes], None]  # sees every frame sent and every good frame received (the .tlog)
_log = logging.getLogger(__name__)
RCVBUF_BYTES = 8 << 20  # asked for; Linux caps it at net.core.rmem_max
MAX_BURST = 500  # datagrams per wake-up: bounds how old the first of a burst is at its step (~20 ms)
#: ``burst_s``, a free-running daemon's: a burst also ends after this long. Starved of the processor (CI,
#: PX4 at 5x beside other SITLs), a daemon handled 180 datagrams a second: 500 made one step every 2.8 s,
#: and PX4 left OFFBOARD for want of its setpoints (the step sends them)
MAX_BURST_S = 0.02
MAX_DATAGRAM = 1400  # bytes of frames packed into one datagram while corked: within a path MTU of 1,500
#: ``busy_wait_s``, a lockstep pair's: how long after a datagram the loop keeps polling for the next before
#: it may sleep; a lockstep peer's turn takes ~0.2-0.5 ms, so the pair stays awake through a flight and
#: idles after it
BUSY_WAIT_S = 0.005
#: a free-running daemon's: through the gaps of a sensor's 10 Hz sweeps and of a 4 Hz own-state stream, so
#: that it sleeps only when its link goes quiet. A vCPU that slept the 8 ms between a sensor's bursts took
#: the next datagram's decision cold (1,000 tracks, 20 trials: p50 0.74-0.79 ms with 5 ms, 0.63 polling through)
FREE_BUSY_WAIT_S = 0.25


def _udp_sockets() -> list[list[str]] | None:
    """/proc/net/udp's rows, split (local address 1, inode 9, drops last); None where it cannot be read."""
    with contextlib.suppress(OSError), open("/proc/net/udp") as fh:
        return [line.split() for line in fh.read().splitlines()[1:]]
    return None


def port_kernel_drops(port: int) -> int | None:
    """Datagrams the kernel dropped on the UDP socket bound to ``port`` (its receive buffer full), from
    /proc/net/udp; None where that cannot be read or holds no such socket."""
    tail = f":{port:04X}"
    return next((int(f[-1]) for f in _udp_sockets() or [] if f[1].endswith(tail)), None)


def own_udp_drops() -> int | None:
    """Datagrams the kernel dropped on this process's IPv4 UDP sockets (a library's, e.g. MAVSDK's, too):
    matched by socket inode in /proc/net/udp; None where that cannot be read."""
    inodes = set()
    with contextlib.suppress(OSError):
        for fd in os.listdir("/proc/self/fd"):
            with contextlib.suppress(OSError):
                target = os.readlink(f"/proc/self/fd/{fd}")
                if target.startswith("socket:["):
                    inodes.add(target[8:-1])
    rows = _udp_sockets()
    return None if rows is None else sum(int(f[-1]) for f in rows if f[9] in inodes)


class UdpLink:
    """``async with UdpLink(endpoint, codec, handler, name) as link: link.send(msg)``.

    Reads are drained: every datagram waiting on the socket is handled in one go, then
    ``on_burst`` runs once — so a consumer that steps per burst (the daemon) does one step for a
    flood of 10,000 track updates, not 10,000 (asyncio's datagram transport hands over one
    datagram per loop iteration).

    Writes can be corked: between ``cork()`` and ``uncork()`` the frames sent are held and then
    go out packed into as few datagrams as ``MAX_DATAGRAM`` allows, in the order they were sent
    (MAVLink over UDP is a byte stream cut at frame boundaries; every GCS parses several frames
    a datagram). A lockstep step's telemetry and its TIMESYNC go out as one datagram, not five.
    """

    def __init__(
        self,
        endpoint: Endpoint,
        codec: Codec,
        handler: Handler,
        name: str,
        *,
        busy_wait_s: float = 0.0,
        peer_rule: PeerRule = ANY_HEARTBEAT,
    ) -> None:
        if endpoint.kind not in ("udpin", "udpout"):
            raise EndpointError(f"{endpoint}: only UDP links are supported here")
        self.endpoint = endpoint
        self.codec = codec
        self.name = name
        self._handler = handler
        self._sock: socket.socket | None = None
        self.peer: tuple[str, int] | None = (endpoint.host, endpoint.port) if endpoint.kind == "udpout" else None
        #: udpin: judges what arrives while there is no peer (the codec's verifier read, never moved)
        self.gate = PeerGate(peer_rule, lambda: codec.verifier)
        self.stats: Counter[str] = Counter()
        self.systems_seen: set[tuple[int, int]] = set()  # (system, component) heard on this link
        self.tap: Tap | None = None
        self.on_burst: Callable[[], None] | None = None
        #: a burst ends after this many seconds of reading too (None: after MAX_BURST datagrams only; a
        #: lockstep SITL reads by the sim's steps, never by the wall clock)
        self.burst_s: float | None = None
        #: udpin: a datagram from an address other than the peer's, before it is dropped (an alert's chance)
        self.on_foreign: Callable[[bytes, tuple[str, int]], None] | None = None
        #: message ids decoded as rows (``Codec.decode``) and handed to ``row_handler``, not ``handler``:
        #: ``take_rows(ids, handler)``
        self.row_ids: frozenset[int] = NO_ROWS
        self.row_handler: RowHandler | None = None
        self._corked: list[bytes] | None = None
        self.busy_wait_s = busy_wait_s  # > 0: poll this long after each datagram before sleeping (_keep_polling)
        self._heard: asyncio.Event | None = asyncio.Event() if busy_wait_s > 0 else None
        self._poller: asyncio.Task[None] | None = None

    async def __aenter__(self) -> UdpLink:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setblocking(False)
        with contextlib.suppress(OSError):  # a burst of 10,000 track updates must not overflow it
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        host = "127.0.0.1" if self.endpoint.host == "localhost" else self.endpoint.host
        if self.endpoint.kind == "udpin":
            sock.bind((host, self.endpoint.port))
        else:
            sock.connect((host, self.endpoint.port))
            self.peer = sock.getpeername()
        self._sock = sock
        asyncio.get_running_loop().add_reader(sock.fileno(), self.read_ready)
        if self._heard is not None:
            self._poller = asyncio.create_task(self._keep_polling(), name=f"{self.name} busy-wait")
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._poller is not None:
            self._poller.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._poller
        drops = self.kernel_drops()
        if drops is not None:
            self.stats["kernel_drops"] = drops  # kept: the socket's counter goes with it
        if self._sock is not None:
            asyncio.get_running_loop().remove_reader(self._sock.fileno())
            self._sock.close()
            self._sock = None

    def fileno(self) -> int:
        """The socket's descriptor: a caller that waits on it itself (the lockstep SITL) calls
        ``read_ready`` when it is readable, as the event loop does."""
        assert self._sock is not None
        return self._sock.fileno()

    def read_ready(self) -> None:
        """Drain the socket: every waiting datagram handled, then ``on_burst`` once."""
        sock = self._sock
        if sock is None:
            return
        until = None if self.burst_s is None else time.monotonic() + self.burst_s
        for n in range(MAX_BURST):
            try:
                data, addr = sock.recvfrom(65536)
            except BlockingIOError:
                if n == 0:
                    return  # nothing waited (a busy-wait's poll): no burst
                break
            except OSError:  # e.g. ICMP port unreachable on a connected socket: the peer is not up yet
                self.stats["recv_errors"] += 1
                break
            self._received(data, addr)
            if until is not None and time.monotonic() > until:
                self.stats["bursts_cut"] += 1  # the rest waits for the next wake-up, after the step
                break
        if self._heard is not None:
            self._heard.set()
        if self.on_burst is not None:
            self.on_burst()

    async def _keep_polling(self) -> None:
        """``busy_wait_s``: after each datagram, for that long, a task that reads the socket and yields
        at once, so the loop never sleeps in its select: a reply within that costs no wake-up. A lockstep
        pair on two processors (``uamcas run --busy-wait``) spends most of a handshake's wait on the
        wake-ups otherwise (on a VM, one across processors is a hypervisor exit); this burns the
        processor for it, so the pair must not share one."""
        heard = self._heard
        assert heard is not None
        while True:
            await heard.wait()
            heard.clear()
            window = self.busy_wait_s
            until = time.monotonic() + window
            while time.monotonic() < until:
                self.read_ready()  # itself: through the loop's select and a callback a poll cost twice as much
                if heard.is_set():
                    heard.clear()
                    until = time.monotonic() + window
                await asyncio.sleep(0)

    @property
    def local_port(self) -> int:
        assert self._sock is not None
        return int(self._sock.getsockname()[1])

    def kernel_drops(self) -> int | None:
        """Datagrams the kernel dropped on this socket (receive buffer full)."""
        return None if self._sock is None else port_kernel_drops(self.local_port)

    def take_rows(self, ids: frozenset[int], handler: RowHandler) -> None:
        """Frames of these message ids to ``handler`` as rows (counted and tapped as messages are)."""
        self.row_ids, self.row_handler = ids, handler

    def send_bytes(self, data: bytes) -> None:
        """Send whole frames (one, or several packed): at once, or held while corked (then a send
        that fails is counted in ``send_errors`` when the held frames go out)."""
        if self._corked is None:
            self.send_ahead(data)
            return
        self._corked.append(data)
        self._sent(data)

    def send_ahead(self, data: bytes) -> None:
        """Send now, even while corked: it leaves before the frames held (a frame routed while a
        speculative step's frames wait for the answer goes out where it would have without them)."""
        if self._write(data):
            self._sent(data)

    def _sent(self, data: bytes) -> None:
        self.stats["tx"] += 1
        if self.tap is not None:
            self.tap(data)

    def cork(self) -> None:
        if self._corked is None:
            self._corked = []

    def discard_held(self) -> None:
        """Drop what was sent since ``cork()`` (a speculative step undone): never sent, not counted (a tap
        has seen it: links that undo do not tap)."""
        if self._corked is not None:
            self.stats["tx"] -= len(self._corked)
        self._corked = None

    @property
    def holding(self) -> bool:
        """Frames were sent since ``cork()``: something goes out at ``uncork()``."""
        return bool(self._corked)

    def uncork(self) -> None:
        held, self._corked = self._corked, None
        if not held:
            return
        if len(held) == 1:
            self._write(held[0])
            return
        out = bytearray()
        for data in held:
            if out and len(out) + len(data) > MAX_DATAGRAM:
                self._write(bytes(out))
                out.clear()
            out += data
        self._write(bytes(out))

    def _write(self, data: bytes) -> bool:
        if self._sock is None or self.peer is None:
            self.stats["no_peer"] += 1
            return False
        try:
            if self.endpoint.kind == "udpout":
                self._sock.send(data)  # connected socket
            else:
                self._sock.sendto(data, self.peer)
        except OSError:  # buffer full, or the peer's port closed (ICMP): count, never raise
            self.stats["send_errors"] += 1
            return False
        self.stats["tx_datagrams"] += 1
        return True

    def send(self, msg: MAVLinkMessage) -> None:
        self.send_bytes(self.codec.encode(msg))

    def release_peer(self) -> bool:
        """udpin: no peer until an address earns it again (by the same rule); False on udpout (fixed)."""
        if self.endpoint.kind != "udpin" or self.peer is None:
            return False
        _log.info("%s: peer %s released: the next to earn it by the rule (%s) is the peer", self.name,
                  _address(self.peer), self.gate.rule.wants)  # fmt: skip
        self.peer = None
        self.stats["peer_released"] += 1
        return True

    def _received(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.peer is None:  # udpin: the peer is earned (mavlink/peer.py), never taken by the first to speak
            reason = self.gate.judge(data, addr, time.monotonic())
            if reason is not None:
                self.stats["peer_refused"] += 1
                self.stats[f"peer_refused_{reason}"] += 1  # the gate has them by address (the alerts, the waiting line)
                return
            self.peer = addr
            self.stats["peer_earned"] += 1
            _log.info("%s: peer %s (earned: %s)", self.name, _address(addr), self.gate.rule.wants)
        elif addr != self.peer:
            self.stats["foreign_peer"] += 1
            if self.on_foreign is not None:
                self.on_foreign(data, addr)
            return
        self.stats["rx_datagrams"] += 1
        deliver(self, self.codec.decode(data, self.row_ids), self._handler)


def _address(addr: tuple[str, int]) -> str:
    return f"{addr[0]}:{addr[1]}"


def deliver(link: Any, msgs: list[Any], handler: Callable[[MAVLinkMessage, Any], None]) -> None:
    """Hand received messages to the link's handler (rows to its ``row_handler``): counted, tapped
    (.tlog), and a message that makes the handler raise is counted and logged — it must never take the
    link down."""
    stats, tap, seen = link.stats, link.tap, link.systems_seen
    for msg in msgs:
        stats["rx"] += 1
        row = type(msg) is tuple
        if row:
            _, system, component, _, frame = msg
            handle = link.row_handler
        else:
            system, component, handle = msg.get_srcSystem(), msg.get_srcComponent(), handler
            frame = bytes(msg.get_msgbuf()) if tap is not None else b""
        if tap is not None:
            tap(frame)
        seen.add((system, component))
        try:
            handle(msg, link)
        except Exception:
            stats["handler_errors"] += 1
            name = mavlink.mavlink_map[msg[0]].msgname if row else msg.get_type()
            _log.exception("%s: error handling %s", link.name, name)
