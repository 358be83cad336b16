"""Starting and stopping the project's own processes (``uamcas sitl``, ``uamcas daemon``) on free ports.

Every process started here is stopped by its PID (SIGTERM, then SIGKILL after 10 s), so a run or a
test never leaves one behind and never depends on a service the machine happens to run.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path
from typing import IO

from uamcas_mav.mavlink.udp import port_kernel_drops

ROOT = Path(__file__).resolve().parent.parent.parent


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_uamcas(args: list[str], output: IO[str] | int | None = subprocess.PIPE) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "uamcas_mav", *args], cwd=ROOT, stdout=output, stderr=subprocess.STDOUT, text=True
    )


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()


def rss_mb(pid: int) -> float:
    """A process's resident memory (VmRSS), MB: what a bench or a soak watches grow."""
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return math.nan


def kernel_drops(port: int) -> int:
    """Datagrams the kernel dropped on the UDP socket bound to ``port``: 0 if there is no such socket."""
    return port_kernel_drops(port) or 0
