"""Per-flight-stack handlers, chosen from the autopilot's HEARTBEAT (``handler_for``)."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.daemon.stacks.ardupilot import ArduPilotHandler
from uamcas_mav.daemon.stacks.base import Command, StackHandler
from uamcas_mav.daemon.stacks.px4 import Px4Handler
from uamcas_mav.geo.frame import Frame

__all__ = ["ArduPilotHandler", "Command", "Px4Handler", "StackHandler", "handler_for"]


def handler_for(heartbeat: Any, mav: Any, frame: Frame, decel_m_s2: float) -> StackHandler:
    """ArduPilot (Copter or Plane/QuadPlane by MAV_TYPE, which the built-in SITL emulates) or PX4."""
    target = (heartbeat.get_srcSystem(), heartbeat.get_srcComponent())
    if heartbeat.autopilot == mavlink.MAV_AUTOPILOT_PX4:
        return Px4Handler(mav, frame, decel_m_s2, target)
    return ArduPilotHandler(mav, frame, int(heartbeat.type), decel_m_s2, target)
