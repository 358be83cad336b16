"""The session's MAVLink telemetry log, in the .tlog format MAVProxy and MAVExplorer read: each
frame prefixed by its wall-clock time, microseconds since the epoch, big-endian uint64.

Written by a thread of its own: the event loop only appends to a buffer. A 1,000-track sensor fills
about 60 kB a second, and on a disk another process fills, the kernel holds any process that dirties
pages: a write from the loop would hold the daemon's decisions with it (the soak with a disk filled
beside it, docs/security.md). A buffer over ``MAX_BUFFER`` bytes (a disk that cannot keep up) drops
frames, counted; a write that fails (a full disk) is counted and logged once, and the daemon flies on.
"""

from __future__ import annotations

import logging
import struct
import threading
import time
from collections import Counter
from pathlib import Path
from typing import BinaryIO

_STAMP = struct.Struct(">Q").pack
_log = logging.getLogger("uamcas.daemon")
FLUSH_S = 0.25
MAX_BUFFER = 32 << 20


class TlogWriter:
    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._fh: BinaryIO | None = path.open("ab")
        self.frames = 0
        self.stats: Counter[str] = Counter()
        self._buf = bytearray()
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._drain, name="tlog", daemon=True)
        self._thread.start()

    def write(self, frame: bytes, t_unix_s: float | None = None) -> None:
        if self._fh is None:
            return
        t = time.time() if t_unix_s is None else t_unix_s
        with self._lock:
            if len(self._buf) > MAX_BUFFER:
                self.stats["dropped"] += 1
                return
            self._buf += _STAMP(int(t * 1e6))
            self._buf += frame
        self.frames += 1

    def _take(self) -> bytes:
        with self._lock:
            data, self._buf = self._buf, bytearray()
        return bytes(data)

    def _drain(self) -> None:
        while not self._closing.wait(FLUSH_S):
            self._write(self._take())

    def _write(self, data: bytes) -> None:
        if not data or self._fh is None:
            return
        try:
            self._fh.write(data)
            self._fh.flush()
        except OSError as exc:
            self.stats["write_errors"] += 1
            if self.stats["write_errors"] == 1:
                _log.error("%s: %s: the .tlog misses what could not be written (counted)", self.path, exc)

    def close(self) -> None:
        if self._fh is None:
            return
        self._closing.set()
        self._thread.join()
        self._write(self._take())
        self._fh.close()
        self._fh = None
