"""Who flies: the mission, the daemon's avoidance, or the pilot.

The daemon commands only while the vehicle flies its mission (AUTO) or the daemon's own guided
manoeuvre. A mode the daemon did not set — the pilot's or a GCS's switch, an autopilot
failsafe, ArduPilot's own AVOID_ADSB — means someone else has taken the vehicle: the daemon stops
commanding and says so, and keeps alerting. It takes up commanding again only once the vehicle
is back in AUTO. Sans-IO: fed the HEARTBEAT's mode and the confirmed commands.

A switch's COMMAND_ACK can overtake the HEARTBEATs that still show the mode before it: PX4 answers
DO_SET_MODE before its next vehicle status, so one HEARTBEAT in MISSION arrives after the ACK of
the switch to OFFBOARD (seen on PX4 SIH: taken for the pilot's switch, the daemon stopped its
setpoints and PX4 fell back to POSCTL). Up to ``STALE_HEARTBEATS`` HEARTBEATs in the mode the
vehicle was in when the command was confirmed are taken as sent before the switch, until the new
mode shows; a vehicle still in the old mode after them has been switched back by someone else.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.daemon.stacks.base import Command, StackHandler

M = mavlink
STALE_HEARTBEATS = 2  # HEARTBEATs in the mode before a confirmed switch, still in flight behind its ACK


@dataclass(frozen=True)
class Handover:
    """A change of who flies, to announce."""

    commanding: bool
    reason: str


class Authority:
    def __init__(self, handler: StackHandler) -> None:
        self.handler = handler
        self.expected_mode: int | None = None  # the mode the daemon's last executed command put it in
        self.hands_off = False
        self.reason = ""
        self.pending_modes: set[int] = set()
        self.mode: int | None = None  # the last HEARTBEAT's
        self._before: int | None = None  # the mode a confirmed switch left, while it may still show
        self._before_left = 0

    @property
    def may_command(self) -> bool:
        return not self.hands_off

    def requested(self, commands: list[Command]) -> None:
        """Commands are on their way: the modes they switch to are the daemon's, not the pilot's,
        even before their COMMAND_ACK arrives (or if it never does)."""
        self.pending_modes = {c.mode for c in commands if c.mode is not None}
        if any(c.command == M.MAV_CMD_DO_REPOSITION for c in commands):
            self.pending_modes.add(self.handler.guided)  # DO_REPOSITION switches to guided by itself

    def executed(self, mode: int | None) -> None:
        """A manoeuvre was confirmed; ``mode`` is the mode it leaves the vehicle in."""
        if mode is not None:
            self.expected_mode = None if mode == self.handler.auto else mode
            self.pending_modes = set()  # from now on a switch to any other mode is someone else's
            if self.mode != mode:
                self._before, self._before_left = self.mode, STALE_HEARTBEATS

    def observe(self, mode: int, airborne: bool) -> Handover | None:
        self.mode = mode
        if self._before is not None and (mode != self._before or self._before_left == 0):
            self._before = None  # the switch showed, or someone else's mode did, or it never came
        if self._before is not None:
            self._before_left -= 1
            return None
        return self._judge(mode, airborne)

    def _judge(self, mode: int, airborne: bool) -> Handover | None:
        h = self.handler
        if not airborne:
            self.expected_mode = None
            if self.hands_off:
                self.hands_off = False
                return Handover(True, "landed")
            return None
        if self.hands_off:
            if mode == h.auto:
                self.hands_off = False
                return Handover(True, f"back in {h.mode_name(mode)}: UAM-CAS commands again")
            return None
        if h.is_own_avoidance(mode):
            return self._take(f"autopilot flies its own avoidance ({h.mode_name(mode)})")
        if mode in self.pending_modes:
            self.expected_mode = None if mode == h.auto else mode
            return None
        if self.expected_mode is not None and mode != self.expected_mode:
            return self._take(f"mode changed to {h.mode_name(mode)} (pilot/GCS)")
        if self.expected_mode is None and mode != h.auto:
            return self._take(f"pilot flies ({h.mode_name(mode)}), not the mission")
        return None

    def _take(self, why: str) -> Handover:
        self.hands_off = True
        self.expected_mode = None
        self.pending_modes = set()
        self.reason = why
        return Handover(False, f"{why}: UAM-CAS stops commanding")
