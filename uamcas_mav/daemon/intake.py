"""What comes in from the autopilot link: admission (the autopilot's vehicle, and its autopilot where only
that one's word counts), then a ``{message type: handler}`` table the daemon's parts register into. The
ADS-B reports, by the thousand a second, come as rows (``Codec.decode``'s) through ``admitted`` alone."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

M = mavlink
Handler = Callable[[Any, Any], None]  # (message, link)
#: what only the autopilot's own component says (ADS-B comes from a receiver's component, 156, as well)
AUTOPILOT_ONLY = frozenset({
    "GLOBAL_POSITION_INT", "COMMAND_ACK", "PARAM_VALUE", "EXTENDED_SYS_STATE", "SYS_STATUS", "ATTITUDE",
    "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK",
    "MISSION_CURRENT", "MISSION_ITEM_REACHED",
})  # fmt: skip
#: the mission protocol's messages (the autopilot's progress, MISSION_CURRENT and MISSION_ITEM_REACHED, is
#: own state, not the protocol)
MISSION_PROTOCOL = frozenset(
    c.msgname for c in M.mavlink_map.values() if c.msgname.startswith("MISSION_")
) - {"MISSION_CURRENT", "MISSION_ITEM_REACHED"}


class Intake:
    def __init__(
        self,
        stats: Counter[str],
        system: Callable[[], int | None],
        seen: Callable[[int, float], None],
        clock: Callable[[], float],
        default: Handler,
    ) -> None:
        self.stats = stats  # the daemon's: before_autopilot, other_system, <message>_other_component
        self._system = system  # the autopilot's system, once locked on
        self._seen, self._clock = seen, clock  # a message id arrived at that time (the streams' rates)
        self._default = default
        self.handlers: dict[str, Handler] = {}

    def register(self, types: Iterable[str], handler: Handler) -> None:
        for t in types:
            self.handlers[t] = handler

    def admitted(self, t: str, system: int, component: int) -> bool:
        """A message from the autopilot's vehicle, and from its autopilot where only that one's counts."""
        locked = self._system()
        if locked is None and t != "HEARTBEAT":
            self.stats["before_autopilot"] += 1
            return False
        if locked is not None and system != locked:
            self.stats["other_system"] += 1
            return False
        if t in AUTOPILOT_ONLY and component != M.MAV_COMP_ID_AUTOPILOT1:
            # another component of the vehicle (a camera, a gimbal, a forged frame): its acknowledgements,
            # mission replies, parameters and states are not the autopilot's (counted, ignored)
            name = "own_state" if t == "GLOBAL_POSITION_INT" else t.lower()
            self.stats[f"{name}_other_component"] += 1
            return False
        return True

    def message(self, msg: Any, link: Any) -> None:
        """The link's handler: admitted, seen, handed to the handler of its type (else the default)."""
        t = msg.get_type()
        if not self.admitted(t, msg.get_srcSystem(), msg.get_srcComponent()):
            return
        self._seen(msg.get_msgId(), self._clock())
        self.handlers.get(t, self._default)(msg, link)
