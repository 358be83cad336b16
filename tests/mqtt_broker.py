"""A real mosquitto for the tests: started on a free TCP port on loopback, stopped (or killed) by its
PID, restartable on the same port. The README's test command installs mosquitto when missing."""

from __future__ import annotations

import asyncio
import contextlib
import getpass
import os
import shutil
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import aiomqtt

MOSQUITTO = shutil.which("mosquitto") or "/usr/sbin/mosquitto"


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Broker:
    def __init__(self, workdir: Path, *, persistence: bool = True) -> None:
        self.port = free_tcp_port()
        self.conf = workdir / "mosquitto.conf"
        # Persistence every second, so that a subscriber's session (and what is queued for it)
        # outlives a SIGKILL: the daemon's outbox covers daemon -> broker, this covers broker -> us.
        # Without it (mosquitto's default) a restarted broker has forgotten every session.
        store = workdir / "mosquitto-db"
        store.mkdir(exist_ok=True)
        kept = f"persistence true\npersistence_location {store}/\nautosave_interval 1\n" if persistence else ""
        # Started as root, mosquitto would drop to its own user, which cannot write here: stay us.
        self.conf.write_text(
            f"listener {self.port} 127.0.0.1\nallow_anonymous true\n{kept}user {getpass.getuser()}\n"
        )
        self.log = workdir / "mosquitto.log"
        self.proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"mqtt://127.0.0.1:{self.port}"

    def start(self) -> None:
        with self.log.open("a") as fh:
            self.proc = subprocess.Popen([MOSQUITTO, "-c", str(self.conf)], stdout=fh, stderr=subprocess.STDOUT)
        end = time.monotonic() + 10
        while time.monotonic() < end:
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", self.port), 0.2):
                return
            time.sleep(0.05)
        raise RuntimeError(f"mosquitto did not come up; see {self.log}")

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.wait()

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.kill()


@contextlib.contextmanager
def broker(workdir: Path, *, persistence: bool = True) -> Iterator[Broker]:
    b = Broker(workdir, persistence=persistence)
    b.start()
    try:
        yield b
    finally:
        b.stop()


class Subscriber:
    """An aiomqtt subscriber in its own thread with a persistent session (QoS 1, clean_session
    False), reconnecting quickly across broker restarts — what an operations centre runs."""

    def __init__(self, port: int, topic: str) -> None:
        self.port, self.topic = port, topic
        self.received: list[tuple[str, bytes, bool]] = []  # topic, payload, retained
        self.connected = threading.Event()
        self._stop = False
        self._thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)
        self._thread.start()
        if not self.connected.wait(10):
            raise RuntimeError("the test subscriber did not connect")

    async def _run(self) -> None:
        while not self._stop:
            try:
                async with aiomqtt.Client(
                    "127.0.0.1", self.port, identifier="uamcas-test-sub", clean_session=False
                ) as c:
                    await c.subscribe(self.topic, qos=1)
                    self.connected.set()
                    async for m in c.messages:
                        self.received.append((str(m.topic), bytes(m.payload), bool(m.retain)))  # type: ignore[arg-type]
                        if self._stop:
                            return
            except aiomqtt.MqttError:
                self.connected.clear()
                await asyncio.sleep(0.1)

    def close(self) -> None:
        self._stop = True
        self._thread.join(1)
