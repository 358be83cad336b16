"""The status file a long-running program rewrites every second (``--status-file``), for ``uamcas
health`` and a container's health check (docs/daemon.md). Below its writers (the daemon, the SITL)
and its reader (``uamcas_mav/ops/health.py``), so that none of them reaches up a layer for it."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any


def write_status(path: Path, data: dict[str, Any]) -> None:
    """Atomically (a reader never sees half a file): to a temporary name, then renamed."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps({"time": time.time(), "pid": os.getpid(), **data}) + "\n")
    tmp.replace(path)
