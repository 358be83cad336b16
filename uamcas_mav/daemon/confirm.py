"""Command confirmation: every command of a manoeuvre is confirmed by its COMMAND_ACK, a rejected or
unanswered one is re-sent a bounded number of times, then the manoeuvre is escalated to the pilot.

Sans-IO and on the daemon's clock (the autopilot's time), so a lockstep run repeats exactly. A
manoeuvre counts as *executed* only when every command in it was accepted: the daemon reports
that, never the request. A newer manoeuvre supersedes whatever of an older one is still open.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.daemon.stacks.base import Command

M = mavlink
ACK_TIMEOUT_S = 1.0
MAX_ATTEMPTS = 3
RETRY_BACKOFF_S = 0.5  # after a rejection: TEMPORARILY_REJECTED asks for a later retry
RESULT_NAME = {k: v.name.removeprefix("MAV_RESULT_") for k, v in M.enums["MAV_RESULT"].items()}


@dataclass
class Group:
    """The commands of one manoeuvre."""

    label: str
    requested_s: float
    track: int | None
    open: list[Command]
    item: Any = None  # what the commands execute (a manoeuvre), handed back in the outcome
    max_attempts: int = MAX_ATTEMPTS
    done: list[Command] = field(default_factory=list)
    modes: list[int] = field(default_factory=list)


@dataclass(frozen=True)
class Outcome:
    label: str
    executed: bool
    t_s: float
    requested_s: float
    track: int | None
    detail: str
    mode: int | None  # the mode the vehicle is in once executed
    item: Any = None


class CommandTracker:
    def __init__(self) -> None:
        self._group: Group | None = None
        self._due: dict[int, tuple[float, int]] = {}  # command -> (re-send at, attempts so far)
        self._why: dict[int, str] = {}  # command -> why it is due again (a rejection), else a timeout
        self.stats: Counter[str] = Counter()

    @property
    def busy(self) -> bool:
        return self._group is not None

    def submit(
        self,
        label: str,
        commands: list[Command],
        now_s: float,
        track: int | None,
        item: Any = None,
        requested_t_s: float | None = None,
        max_attempts: int = MAX_ATTEMPTS,
    ) -> list[Any]:
        """Start a manoeuvre; returns the messages to send now. ``now_s`` is the time-out clock;
        ``requested_t_s`` (default ``now_s``) the time to report the request at; ``max_attempts`` 1 for
        a command whose re-send could do harm (a MISSION_START that finds the vehicle disarmed)."""
        if self._group is not None:
            self.stats["superseded"] += 1
        acked = [c for c in commands if c.command >= 0]
        req = now_s if requested_t_s is None else requested_t_s
        self._group = Group(label, req, track, acked, item, max_attempts) if acked else None
        self._due = {c.command: (now_s + ACK_TIMEOUT_S, 1) for c in acked}
        self._why = {}
        self.stats["commands_sent"] += len(acked)
        return [c.msg for c in commands]

    def cancel(self) -> None:
        """Forget the open manoeuvre (the pilot took over: no more re-sends)."""
        if self._group is not None:
            self.stats["cancelled"] += 1
        self._group = None

    def on_ack(self, command: int, result: int, now_s: float) -> Outcome | None:
        g = self._group
        match = next((c for c in g.open if c.command == command), None) if g else None
        if g is None or match is None:
            self.stats["ack_unmatched"] += 1
            return None
        attempts = self._due[command][1]
        if result == M.MAV_RESULT_IN_PROGRESS:
            self._due[command] = (now_s + ACK_TIMEOUT_S, attempts)  # still going: wait again
            return None
        if result != M.MAV_RESULT_ACCEPTED:
            name = RESULT_NAME.get(result, str(result))
            self.stats[f"rejected_{name}"] += 1
            self._why[command] = name
            if attempts >= g.max_attempts:
                return self._fail(g, now_s, command, attempts)
            self._due[command] = (now_s + RETRY_BACKOFF_S, attempts)
            return None
        g.open.remove(match)
        g.done.append(match)
        if g.open:
            return None
        self._group = None
        modes = [c.mode for c in g.done if c.mode is not None]
        return Outcome(g.label, True, now_s, g.requested_s, g.track, "accepted", modes[-1] if modes else None, g.item)

    def poll(self, now_s: float) -> tuple[list[Any], Outcome | None]:
        """Re-send what is due; returns (messages to send, a failure once the attempts ran out)."""
        g = self._group
        if g is None:
            return [], None
        resend: list[Any] = []
        for c in g.open:
            due_s, attempts = self._due[c.command]
            if now_s < due_s:
                continue
            if c.command not in self._why:
                self.stats["ack_timeout"] += 1
                self._why[c.command] = "no COMMAND_ACK"
            if attempts >= g.max_attempts:
                return resend, self._fail(g, now_s, c.command, attempts)
            del self._why[c.command]
            if hasattr(c.msg, "confirmation"):
                c.msg.confirmation = attempts  # COMMAND_LONG: a re-send carries its attempt number
            self._due[c.command] = (now_s + ACK_TIMEOUT_S, attempts + 1)
            self.stats["retries"] += 1
            resend.append(c.msg)
        return resend, None

    def _fail(self, g: Group, now_s: float, command: int, attempts: int) -> Outcome:
        self._group = None
        self.stats["escalated"] += 1
        why = f"{_cmd_name(command)} {self._why.pop(command, 'failed')} after {attempts} attempts"
        return Outcome(g.label, False, now_s, g.requested_s, g.track, why, None, g.item)


def _cmd_name(command: int) -> str:
    e = M.enums["MAV_CMD"].get(command)
    return e.name.removeprefix("MAV_CMD_") if e is not None else f"command {command}"
