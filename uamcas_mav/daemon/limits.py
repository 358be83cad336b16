"""The real vehicle's limits against what the configuration assumes.

The envelopes and manoeuvre timings of a configuration (SPEC Island 2) assume its cruise speed
and its climb / descent rates. A real stack flies at *its* parameters: PX4's default
MPC_Z_VEL_MAX_DN of 1.5 m/s against the multicopter's 2.0 made a descend-and-hover come too late
(issue: real flight stacks). So on acquiring the autopilot the daemon reads the stack's limits
(the handler names them) and says — STATUSTEXT, event, MQTT — where they differ: a slower climb or
descent than assumed (a descend-and-hover comes late), a faster cruise (the envelopes are sized
from the own speed), or a slower one (a heading change gains less separation per second of
closing than the manoeuvre assumes: the SITL QuadPlane at 34 m/s instead of the tilt-rotor's 67 m/s
clears the warning envelope by metres, not hundreds of metres). A faster climb or descent is fine.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from uamcas_mav.islands.configurations import Configuration

Quantity = Literal["cruise_m_s", "climb_m_s", "descent_m_s"]
TOLERANCE = 0.05  # 5 %: rounding of cm/s parameters is not a shortfall


@dataclass(frozen=True)
class LimitParam:
    quantity: Quantity
    names: tuple[str, ...]  # the first one the stack has is used (names change between versions)
    scale: float  # to SI: 0.01 for cm/s


@dataclass(frozen=True)
class Finding:
    quantity: Quantity
    param: str
    stack_value: float
    assumed: float
    short: bool  # True: the vehicle flies slower than assumed (False: a faster cruise)

    def describe(self) -> str:
        what = self.quantity.removesuffix("_m_s")
        return f"{what} {self.stack_value:.1f} m/s ({self.param}) vs {self.assumed:.1f} assumed"


def check(limits: tuple[LimitParam, ...], values: dict[str, float], config: Configuration) -> list[Finding]:
    found = []
    for lim in limits:
        name = next((n for n in lim.names if n in values), None)
        if name is None:
            continue
        v = values[name] * lim.scale
        assumed = float(getattr(config, lim.quantity))
        if lim.quantity == "cruise_m_s" and v > assumed * (1 + TOLERANCE):
            found.append(Finding(lim.quantity, name, v, assumed, False))
        elif v < assumed * (1 - TOLERANCE):
            found.append(Finding(lim.quantity, name, v, assumed, True))
    return found


def names(limits: tuple[LimitParam, ...]) -> list[str]:
    return [n for lim in limits for n in lim.names]
