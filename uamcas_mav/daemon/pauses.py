"""The garbage collector's pauses, timed (``stats.json`` ``gc``). A collection runs inside whatever
Python code allocated last, a decision's path included: its longest pause is how much of a decision
latency's tail the collector can own."""

from __future__ import annotations

import gc
import time
from collections import Counter
from typing import Any


class GcPauses:
    def __init__(self) -> None:
        self.counts: Counter[str] = Counter()  # gen0 / gen1 / gen2 collections, and those of 1 ms or more
        self.max_ms = 0.0
        self.total_ms = 0.0
        self._started = 0.0

    def install(self) -> None:
        if self._on not in gc.callbacks:
            gc.callbacks.append(self._on)

    def remove(self) -> None:
        if self._on in gc.callbacks:
            gc.callbacks.remove(self._on)

    def _on(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._started = time.perf_counter()
            return
        ms = (time.perf_counter() - self._started) * 1e3
        self.counts[f"gen{info['generation']}"] += 1
        self.total_ms += ms
        self.max_ms = max(self.max_ms, ms)
        if ms >= 1.0:
            self.counts["over_1ms"] += 1

    def report(self) -> dict[str, Any]:
        return {**self.counts, "max_ms": round(self.max_ms, 3), "total_ms": round(self.total_ms, 1)}
