"""The daemon's clock: the autopilot's time, never the wall clock.

Lockstep: the sim time of each TIMESYNC request. Free-running (a real flight stack, or the SITL
in real or accelerated time): the newest GLOBAL_POSITION_INT ``time_boot_ms``. Track timestamps,
hold times and command time-outs all live on the clock the own state is stamped with, so the
daemon behaves the same at any speed-up, and a stalled link stalls its time-outs too.
"""

from __future__ import annotations

import math

#: the fastest an autopilot's clock runs against the wall's (a SITL at a speed-up, lockstep included)
MAX_RATE = 1000.0
JUMP_SLACK_S = 10.0
#: a rebooted autopilot's clock starts again near 0: a clock that goes back to later than this is no reboot
REBOOT_MAX_S = 300.0


class AutopilotClock:
    """``observe`` judges each time stamp: ``"ok"``, ``"rebooted"`` (the clock went back to near 0), or
    ``"implausible"`` (forward faster than any clock runs against the wall's, back to a time no reboot
    starts at, or back once without the next stamp following on: a corrupted or forged frame, dropped
    by the caller and counted here; the first stamp of a genuine reboot is dropped too)."""

    def __init__(self) -> None:
        self.t_s = math.nan
        self.reboots = 0
        self.implausible = 0
        self._wall_s = math.nan  # the wall time of the last accepted stamp
        self._back: tuple[float, float] | None = None  # a stamp back near 0, waiting for the next to confirm it

    @property
    def valid(self) -> bool:
        return math.isfinite(self.t_s)

    def observe(self, boot_s: float, wall_s: float) -> str:
        if not math.isfinite(boot_s):
            self.implausible += 1
            return "implausible"
        if not self.valid:
            self.t_s, self._wall_s = boot_s, wall_s
            return "ok"
        if boot_s < self.t_s - 1.0:
            back, self._back = self._back, (boot_s, wall_s)
            # a reboot is two stamps in a row on the new clock, the second later than the first and no
            # faster: one stamp near 0 is as likely a corrupted or forged frame, dropped
            if boot_s > REBOOT_MAX_S or back is None or not self._follows(back, boot_s, wall_s):
                self.implausible += 1
                return "implausible"
            self._back = None
            self.reboots += 1
            self.t_s, self._wall_s = boot_s, wall_s
            return "rebooted"
        self._back = None  # the old clock goes on
        if boot_s - self.t_s > MAX_RATE * max(wall_s - self._wall_s, 0.0) + JUMP_SLACK_S:
            self.implausible += 1
            return "implausible"
        if boot_s > self.t_s:
            self.t_s, self._wall_s = boot_s, wall_s
        return "ok"

    @staticmethod
    def _follows(before: tuple[float, float], boot_s: float, wall_s: float) -> bool:
        t0, w0 = before
        return t0 < boot_s <= t0 + MAX_RATE * max(wall_s - w0, 0.0) + JUMP_SLACK_S
