"""Starting a flight's processes (the daemon, the emitter) with their logs, and waiting for the daemon's
link: what the lockstep runner (``runner/run.py``) and the real-stack runner (``runner/stack.py``)
share, below both."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

from uamcas_mav.daemon.app import LISTENING
from uamcas_mav.runner.processes import start_uamcas
from uamcas_mav.scenario import Scenario


def start_logged(args: list[str], log: Path) -> subprocess.Popen:
    """``uamcas ARGS`` with its output in ``log``."""
    with log.open("w") as fh:
        return start_uamcas(args, fh)


def daemon_routes(scenario: Scenario) -> str:
    """The daemon's ``--routes`` for a scenario: its route first, the other as the alternative."""
    return "route1,route2" if scenario.route == "route1" else f"{scenario.route},route1"


def wait_listening(log: Path, proc: subprocess.Popen, timeout_s: float = 30.0) -> None:
    """Wait until the daemon says its link is up (its socket bound: the SITL's first frames are not lost)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise RuntimeError(f"the daemon exited early; see {log}")
        if LISTENING in log.read_text():
            return
        time.sleep(0.05)
    raise RuntimeError(f"the daemon did not come up within {timeout_s} s; see {log}")
