"""Link loss: no autopilot HEARTBEAT for 3 s. Sans-IO, fed monotonic seconds by the daemon."""

from __future__ import annotations

from dataclasses import dataclass

LINK_TIMEOUT_S = 3.0


@dataclass
class LinkWatch:
    timeout_s: float = LINK_TIMEOUT_S
    last_heard_s: float | None = None
    lost_since_s: float | None = None
    losses: int = 0

    @property
    def up(self) -> bool:
        return self.last_heard_s is not None and self.lost_since_s is None

    def heard(self, now_s: float) -> float | None:
        """A heartbeat; returns the outage's length if this ends one."""
        self.last_heard_s = now_s
        if self.lost_since_s is not None:
            outage, self.lost_since_s = now_s - self.lost_since_s, None
            return outage
        return None

    def poll(self, now_s: float) -> bool:
        """True once, when the link has just been declared lost."""
        if self.last_heard_s is None or self.lost_since_s is not None:
            return False
        if now_s - self.last_heard_s > self.timeout_s:
            self.lost_since_s = self.last_heard_s
            self.losses += 1
            return True
        return False
