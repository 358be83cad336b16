"""Free-running daemon tests: the SITL and the daemon as separate processes with a UDP proxy between
them that the test controls — it can cut the link, inject hostile datagrams on the daemon's link
and see everything the daemon sends. Processes are stopped by their PID; ports are free ones."""

from __future__ import annotations

import contextlib
import json
import random
import selectors
import socket
import subprocess
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.signing import frames
from uamcas_mav.mavlink.statustext import reassemble
from uamcas_mav.runner.processes import free_udp_port, start_uamcas, stop

__all__ = ["free_udp_port"]

ROOT = Path(__file__).resolve().parent.parent
SCENARIO_5 = ROOT / "scenarios/airborne/05_drone_headon_predictable.toml"


@dataclass
class LinkFaults:
    """What a bad radio does to datagrams, each direction alike, each drawn from its own seeded generator
    (the faults one way are then the same whatever the timing that interleaves the two ways)."""

    drop: float = 0.0  # the share lost
    duplicate: float = 0.0  # the share sent twice
    reorder: float = 0.0  # the share held back and sent after the next one
    seed: int = 0


class UdpProxy:
    """SITL <-> proxy <-> daemon. ``cut`` drops both directions; ``faults`` drop, duplicate and reorder
    datagrams (counted in ``fault_counts``); ``inject`` sends to the daemon from the address it pinned
    as its peer; ``from_daemon`` holds every message the daemon sent; ``to_daemon`` counts every
    datagram sent to the daemon (forwarded, duplicated or injected)."""

    def __init__(self, daemon_port: int, faults: LinkFaults | None = None) -> None:
        self.sitl_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sitl_side.bind(("127.0.0.1", 0))
        self.port = self.sitl_side.getsockname()[1]  # the SITL's --cas points here
        self.daemon_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.daemon_side.bind(("127.0.0.1", 0))
        self.daemon_addr = ("127.0.0.1", daemon_port)
        self.sitl_addr: tuple[str, int] | None = None
        self.cut = False
        self.drop_to_sitl: Callable[[Any], bool] | None = None  # drop chosen daemon messages
        self.from_daemon: list[Any] = []
        self.forwarded = 0  # datagrams sent to the daemon by the proxy's thread
        self.injected = 0  # ... by inject (the test's thread: two counters, no lost update)
        self.fault_counts: Counter[str] = Counter()
        self.faults = faults
        self._held: dict[str, bytes | None] = {"to": None, "from": None}
        self._raw: dict[str, list[bytes]] = {"to": [], "from": []}  # every datagram, both ways
        self._codec = Codec(255, 0)
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._renewed: socket.socket | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @property
    def faults(self) -> LinkFaults | None:
        return self._faults

    @faults.setter
    def faults(self, faults: LinkFaults | None) -> None:
        """Set before or during a flight: the generators start from the faults' seed either way."""
        self._faults = faults
        seed = faults.seed if faults else 0
        self._rng = {way: random.Random(f"{seed}:{way}") for way in ("to", "from")}

    def new_port(self) -> int:
        """From now on, forward to the daemon from another port (an autopilot rebooted, or a NAT's new
        mapping): the daemon sees a new address. The old socket is closed; returns the new port."""
        side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        side.bind(("127.0.0.1", 0))
        with self._lock:
            self._renewed = side
        wait_for(lambda: self.daemon_side is side, 5, "the proxy's new port")
        return side.getsockname()[1]

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.sitl_side, selectors.EVENT_READ)
        sel.register(self.daemon_side, selectors.EVENT_READ)
        while not self._stop.is_set():
            with self._lock:
                renewed, self._renewed = self._renewed, None
            if renewed is not None:
                sel.unregister(self.daemon_side)
                self.daemon_side.close()
                self.daemon_side = renewed
                sel.register(renewed, selectors.EVENT_READ)
            for key, _ in sel.select(0.1):
                data, addr = key.fileobj.recvfrom(65536)  # type: ignore[union-attr]
                with self._lock:
                    self._raw["to" if key.fileobj is self.sitl_side else "from"].append(data)
                if key.fileobj is self.sitl_side:
                    self.sitl_addr = addr
                    if not self.cut:
                        self._pass("to", data)
                else:
                    msgs = self._codec.decode(data)
                    with self._lock:
                        self.from_daemon.extend(msgs)
                    if self.cut or self.sitl_addr is None:
                        continue
                    if self.drop_to_sitl is not None and any(self.drop_to_sitl(m) for m in msgs):
                        continue
                    self._pass("from", data)

    def _pass(self, way: str, data: bytes) -> None:
        """Forward one datagram, through the faults if there are any."""
        out = [data]
        f = self.faults
        if f is not None:
            rng = self._rng[way]
            if rng.random() < f.drop:
                self.fault_counts[f"dropped_{way}"] += 1
                out = []
            elif rng.random() < f.duplicate:
                self.fault_counts[f"duplicated_{way}"] += 1
                out = [data, data]
            if out and self._held[way] is None and rng.random() < f.reorder:
                self.fault_counts[f"reordered_{way}"] += 1
                self._held[way], out = out[0], out[1:]
            elif out and self._held[way] is not None:
                out.append(self._held[way])  # the held one goes after this one: reordered
                self._held[way] = None
        for d in out:
            if way == "to":
                self.daemon_side.sendto(d, self.daemon_addr)
                self.forwarded += 1
            else:
                assert self.sitl_addr is not None
                self.sitl_side.sendto(d, self.sitl_addr)

    def to_daemon_frames(self) -> list[bytes]:
        """The frames the SITL sent towards the daemon, as bytes."""
        return self._frames("to")

    def daemon_frames(self) -> list[bytes]:
        """The frames the daemon sent, as bytes."""
        return self._frames("from")

    def _frames(self, way: str) -> list[bytes]:
        with self._lock:
            raw = list(self._raw[way])
        return [f for d in raw for f in frames(d)[0]]

    def inject(self, data: bytes) -> None:
        self.daemon_side.sendto(data, self.daemon_addr)
        self.injected += 1

    @property
    def to_daemon(self) -> int:
        return self.forwarded + self.injected

    def sent(self, type_: str) -> list[Any]:
        with self._lock:
            return [m for m in self.from_daemon if m.get_type() == type_]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.sitl_side.close()
        self.daemon_side.close()


def wait_for(predicate: Callable[[], Any], timeout_s: float, what: str) -> Any:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


@contextlib.contextmanager
def process(args: list[str], log: Path) -> Iterator[subprocess.Popen]:
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("w") as fh:
        proc = start_uamcas(args, fh)
    try:
        yield proc
    finally:
        stop(proc)


def daemon_args(port: int, config: str, log_dir: Path, *extra: str) -> list[str]:
    return ["daemon", "--master", f"udpin:127.0.0.1:{port}", "--config", config, "--log-dir", str(log_dir), *extra]


def sitl_args(cas_port: int, config: str, speedup: float, *extra: str, scenario: Path = SCENARIO_5) -> list[str]:
    return [
        "sitl", "--scenario", str(scenario), "--config", config, "--cas", f"udpout:127.0.0.1:{cas_port}",
        "--no-link", "gcs", "--no-link", "api", "--speedup", str(speedup), "--duration", "3000", *extra,
    ]  # fmt: skip


def events(log_dir: Path) -> list[dict[str, Any]]:
    f = log_dir / "events.jsonl"
    return [json.loads(line) for line in f.read_text().splitlines()] if f.exists() else []


def stats(log_dir: Path) -> dict[str, Any]:
    return json.loads((log_dir / "stats.json").read_text())


def log_has(log: Path, text: str) -> bool:
    return log.exists() and text in log.read_text()


def statustexts(proxy: UdpProxy) -> list[tuple[int, str]]:
    """Every STATUSTEXT message, long ones put together from their chunks as a GCS does."""
    out, parts = [], {}
    for m in proxy.sent("STATUSTEXT"):
        if m.id == 0:
            out.append((m.severity, m.text))
            continue
        parts.setdefault(m.id, []).append((m.chunk_seq, m.text.encode()))
        if len(m.text.encode()) < 50:  # the last chunk
            out.append((m.severity, reassemble(parts.pop(m.id))))
    return out


def commands(proxy: UdpProxy, command: int) -> list[Any]:
    return [m for m in proxy.sent("COMMAND_LONG") + proxy.sent("COMMAND_INT") if m.command == command]


M = mavlink
