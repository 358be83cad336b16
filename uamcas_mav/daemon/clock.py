"""The daemon's clock: the autopilot's time, never the wall clock.

Lockstep: the sim time of each TIMESYNC request. Free-running (a real flight stack, or the SITL
in real or accelerated time): the newest GLOBAL_POSITION_INT ``time_boot_ms``. Track timestamps,
hold times and command time-outs all live on the clock the own state is stamped with, so the
daemon behaves the same at any speed-up, and a stalled link stalls its time-outs too.
"""

from __future__ import annotations

import math


class AutopilotClock:
    def __init__(self) -> None:
        self.t_s = math.nan
        self.reboots = 0

    @property
    def valid(self) -> bool:
        return math.isfinite(self.t_s)

    def observe(self, boot_s: float) -> bool:
        """A time stamp from the autopilot; True if its clock restarted (a reboot)."""
        if not math.isfinite(boot_s):
            return False
        rebooted = self.valid and boot_s < self.t_s - 1.0
        if rebooted:
            self.reboots += 1
            self.t_s = boot_s
        elif not self.valid or boot_s > self.t_s:
            self.t_s = boot_s
        return rebooted
