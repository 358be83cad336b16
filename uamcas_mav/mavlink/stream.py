"""MAVLink over a byte stream: TCP (an autopilot's ``tcp:127.0.0.1:5760``) and serial (a telemetry
radio or the companion UART). Same interface as ``UdpLink``. A dropped TCP connection is
re-dialled every second (the daemon's link watch reports the outage); a serial device that
vanishes is re-opened the same way.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import termios
from collections import Counter
from collections.abc import Callable

from uamcas_mav.mavlink.codec import Codec, MAVLinkMessage
from uamcas_mav.mavlink.endpoint import Endpoint, EndpointError
from uamcas_mav.mavlink.udp import Handler, Tap, deliver

_log = logging.getLogger(__name__)
REDIAL_S = 1.0
BAUDS = {b: getattr(termios, f"B{b}") for b in (9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)}


class StreamLink:
    def __init__(self, endpoint: Endpoint, codec: Codec, handler: Handler, name: str) -> None:
        if endpoint.kind not in ("tcp", "serial"):
            raise EndpointError(f"{endpoint}: not a stream link")
        if endpoint.kind == "serial" and endpoint.baud not in BAUDS:
            raise EndpointError(f"{endpoint}: baud rate {endpoint.baud} not one of {sorted(BAUDS)}")
        self.endpoint = endpoint
        self.codec = codec
        self.name = name
        self._handler = handler
        self.stats: Counter[str] = Counter()
        self.systems_seen: set[tuple[int, int]] = set()
        self.tap: Tap | None = None
        self.on_burst: Callable[[], None] | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._fd: int | None = None
        self._task: asyncio.Task[None] | None = None

    async def __aenter__(self) -> StreamLink:
        self._task = asyncio.create_task(self._run(), name=f"{self.name}-link")
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        self._close()

    def _close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        if self._fd is not None:
            with contextlib.suppress(OSError, ValueError):
                asyncio.get_running_loop().remove_reader(self._fd)
            os.close(self._fd)
            self._fd = None

    async def _run(self) -> None:
        while True:
            try:
                if self.endpoint.kind == "tcp":
                    await self._tcp()
                else:
                    await self._serial()
            except (OSError, asyncio.IncompleteReadError) as exc:
                self.stats["disconnects"] += 1
                _log.warning("%s: %s; re-dialling in %.0f s", self.endpoint, exc, REDIAL_S)
            self._close()
            await asyncio.sleep(REDIAL_S)

    async def _tcp(self) -> None:
        reader, self._writer = await asyncio.open_connection(self.endpoint.host, self.endpoint.port)
        self.stats["connects"] += 1
        while data := await reader.read(65536):
            self._received(data)
        raise ConnectionResetError("connection closed by the autopilot")

    async def _serial(self) -> None:
        fd = os.open(self.endpoint.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        self._fd = fd
        if os.isatty(fd):
            attrs = termios.tcgetattr(fd)
            attrs[0] = attrs[1] = attrs[3] = 0  # raw: no input, output or local processing
            attrs[2] = termios.CS8 | termios.CREAD | termios.CLOCAL
            attrs[4] = attrs[5] = BAUDS[self.endpoint.baud]
            termios.tcsetattr(fd, termios.TCSANOW, attrs)
        self.stats["connects"] += 1
        gone = asyncio.get_running_loop().create_future()

        def readable() -> None:
            try:
                data = os.read(fd, 65536)
            except BlockingIOError:
                return
            except OSError as exc:
                if not gone.done():
                    gone.set_exception(exc)
                return
            if not data:
                if not gone.done():
                    gone.set_exception(ConnectionResetError("serial device closed"))
                return
            self._received(data)

        asyncio.get_running_loop().add_reader(fd, readable)
        await gone

    def release_peer(self) -> bool:
        """``UdpLink``'s interface: a byte stream's peer is the other end, nothing to release."""
        return False

    def send_bytes(self, data: bytes) -> None:
        try:
            if self._writer is not None:
                self._writer.write(data)
            elif self._fd is not None:
                os.write(self._fd, data)
            else:
                self.stats["no_peer"] += 1
                return
        except OSError:
            self.stats["send_errors"] += 1
            return
        self.stats["tx"] += 1
        if self.tap is not None:
            self.tap(data)

    def cork(self) -> None:
        """``UdpLink``'s interface; a byte stream has no datagrams to pack (TCP coalesces writes itself)."""

    def uncork(self) -> None:
        pass

    holding = False

    def send(self, msg: MAVLinkMessage) -> None:
        self.send_bytes(self.codec.encode(msg))

    def _received(self, data: bytes) -> None:
        self.stats["rx_bytes"] += len(data)
        deliver(self, self.codec.decode_stream(data), self._handler)
        if self.on_burst is not None:
            self.on_burst()
