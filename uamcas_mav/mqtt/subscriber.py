"""The subscriber's half of the no-loss contract: drop duplicates by ``seq``, report gaps.

QoS 1 delivers at least once, so a PUBACK lost in a broker restart means one event arrives
twice; a gap in ``seq`` means events were lost (only the outbox's overflow can cause one).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any


@dataclass
class Dedupe:
    last_seq: dict[str, int] = field(default_factory=dict)  # per vehicle
    duplicates: int = 0
    gaps: list[tuple[int, int]] = field(default_factory=list)

    def accept(self, payload: bytes) -> dict[str, Any] | None:
        """The event, or None if it is a duplicate or carries no sequence number (QoS 0, status)."""
        event = json.loads(payload)
        seq = event.get("seq")
        if seq is None:
            return event
        vehicle = event["vehicle"]
        last = self.last_seq.get(vehicle, 0)
        if seq <= last:
            self.duplicates += 1
            return None
        if seq != last + 1 and last:
            self.gaps.append((last + 1, seq - 1))
        self.last_seq[vehicle] = seq
        return event
