"""The session's MAVLink telemetry log, in the .tlog format MAVProxy and MAVExplorer read: each
frame prefixed by its wall-clock time, microseconds since the epoch, big-endian uint64."""

from __future__ import annotations

import struct
import time
from pathlib import Path
from typing import BinaryIO

_STAMP = struct.Struct(">Q").pack


class TlogWriter:
    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._fh: BinaryIO | None = path.open("ab")
        self.frames = 0

    def write(self, frame: bytes, t_unix_s: float | None = None) -> None:
        if self._fh is None:
            return
        t = time.time() if t_unix_s is None else t_unix_s
        self._fh.write(_STAMP(int(t * 1e6)) + frame)
        self.frames += 1

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
