"""Start ``uamcas sitl`` as a separate process on free UDP ports; stop it by its PID."""

from __future__ import annotations

import contextlib
import subprocess
from collections.abc import Iterator

from uamcas_mav.runner.processes import free_udp_port, start_uamcas, stop

__all__ = ["free_udp_port", "sitl_process"]


@contextlib.contextmanager
def sitl_process(*args: str) -> Iterator[subprocess.Popen]:
    proc = start_uamcas(["sitl", *args])
    try:
        yield proc
    finally:
        stop(proc)
