"""What every bench prints first (the machine it ran on) and how it bounds what it waits for."""

from __future__ import annotations

import os
import platform
import time


def machine() -> str:
    import numpy

    cpu = platform.processor() or platform.machine()
    return (f"{platform.node()}: {os.cpu_count()} cores, {cpu}, Python {platform.python_version()}, "
            f"numpy {numpy.__version__}, {time.strftime('%Y-%m-%d %H:%M')}")  # fmt: skip


class Deadline:
    """A bound on one wait: ``expired`` once ``seconds`` have passed; ``why`` says what was awaited."""

    def __init__(self, seconds: float, why: str) -> None:
        self.end = time.perf_counter() + seconds
        self.seconds = seconds
        self.why = why

    @property
    def expired(self) -> bool:
        return time.perf_counter() > self.end

    def check(self) -> None:
        if self.expired:
            raise TimeoutError(f"gave up after {self.seconds:.0f} s waiting for {self.why}")
