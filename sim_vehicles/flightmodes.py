"""Flight modes numbered exactly as ArduPilot numbers them, so every GCS shows the right names.

Choice: ArduPilot, not PX4. The multicopter announces a copter MAV_TYPE and flies ArduCopter's
mode numbers; the winged configurations announce a VTOL MAV_TYPE (as ArduPlane QuadPlane does
with Q_MAV_TYPE set) and fly ArduPlane's. Each mode maps to one of the simulator's behaviours.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Behaviour = Literal["hold", "auto", "guided", "rtl", "land"]

# ArduCopter (ArduCopter/mode.h)
COPTER_MODES: dict[int, tuple[str, Behaviour]] = {
    0: ("STABILIZE", "hold"),
    2: ("ALT_HOLD", "hold"),
    3: ("AUTO", "auto"),
    4: ("GUIDED", "guided"),
    5: ("LOITER", "hold"),
    6: ("RTL", "rtl"),
    9: ("LAND", "land"),
    16: ("POSHOLD", "hold"),
    17: ("BRAKE", "hold"),
}

# ArduPlane with QuadPlane (ArduPlane/mode.h)
PLANE_MODES: dict[int, tuple[str, Behaviour]] = {
    0: ("MANUAL", "hold"),
    5: ("FBWA", "hold"),
    10: ("AUTO", "auto"),
    11: ("RTL", "rtl"),
    12: ("LOITER", "hold"),
    15: ("GUIDED", "guided"),
    17: ("QSTABILIZE", "hold"),
    18: ("QHOVER", "hold"),
    19: ("QLOITER", "hold"),
    20: ("QLAND", "land"),
    21: ("QRTL", "rtl"),
}


@dataclass(frozen=True)
class ModeTable:
    family: Literal["copter", "plane"]
    modes: dict[int, tuple[str, Behaviour]]
    initial: int  # the mode on the ground at boot
    guided: int
    hold: int
    auto: int
    land: int
    rtl: int

    def name(self, number: int) -> str:
        return self.modes[number][0] if number in self.modes else f"MODE({number})"

    def number(self, name: str) -> int:
        for k, (n, _) in self.modes.items():
            if n == name.upper():
                return k
        raise KeyError(name)


COPTER = ModeTable("copter", COPTER_MODES, initial=5, guided=4, hold=5, auto=3, land=9, rtl=6)
PLANE = ModeTable("plane", PLANE_MODES, initial=19, guided=15, hold=19, auto=10, land=20, rtl=21)


def table_for(winged: bool) -> ModeTable:
    return PLANE if winged else COPTER
