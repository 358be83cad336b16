"""The subscriber's half of the no-loss contract: drop duplicates by ``seq``, report gaps.

QoS 1 delivers at least once, so a PUBACK lost in a broker restart means one event arrives
twice. A gap in ``seq`` means events did not reach this subscriber: the outbox's overflow, or a
broker that restarted without persistence and forgot this subscriber's session while the daemon
published. The subscriber asks the daemon to publish them again (``replay_request``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any


@dataclass
class Dedupe:
    """Per vehicle: the newest ``seq`` seen and the ones skipped on the way (``missing``). A skipped
    seq that arrives later (a replay, ``replay_request``) fills its gap; anything else seen before is
    a duplicate."""

    last_seq: dict[str, int] = field(default_factory=dict)
    missing: dict[str, set[int]] = field(default_factory=dict)
    duplicates: int = 0
    gaps: list[tuple[int, int]] = field(default_factory=list)  # every gap when first seen

    def accept(self, payload: bytes) -> dict[str, Any] | None:
        """The event, or None if it is a duplicate. Events without a sequence number (QoS 0, status,
        replay/done) pass through."""
        event = json.loads(payload)
        seq = event.get("seq")
        if seq is None:
            return event
        vehicle = event["vehicle"]
        last = self.last_seq.get(vehicle, 0)
        missing = self.missing.setdefault(vehicle, set())
        if seq <= last:
            if seq in missing:
                missing.discard(seq)
                return event
            self.duplicates += 1
            return None
        if seq != last + 1 and last:
            self.gaps.append((last + 1, seq - 1))
            missing.update(range(last + 1, seq))
        self.last_seq[vehicle] = seq
        return event

    def replay_request(self, vehicle: str) -> bytes | None:
        """What to publish on ``uamcas/v1/<vehicle>/replay/request`` to have the gaps filled, or None."""
        missing = self.missing.get(vehicle)
        if not missing:
            return None
        return json.dumps({"from_seq": min(missing), "to_seq": max(missing)}).encode()
