"""A route of Island 1 as a MAVLink mission: vertical take-off at V1, waypoints at cruise altitude,
landing at the destination; and the MISSION_ITEM_INT that carries one item (altitudes above V1,
which is home, so MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)."""

from __future__ import annotations

import math
from typing import Any, Literal, NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.islands.geography import Geography

Convention = Literal["ardupilot", "ardupilot_vtol", "px4"]


class RouteItem(NamedTuple):
    command: int
    lat_deg: float
    lon_deg: float
    alt_m: float  # above the take-off vertiport


def route_mission(geography: Geography, route: str) -> list[RouteItem]:
    r = geography.routes[route]
    cruise = geography.cruise_altitude_m
    items = [RouteItem(mavlink.MAV_CMD_NAV_TAKEOFF, r.lat_deg[0], r.lon_deg[0], cruise)]
    items += [
        RouteItem(mavlink.MAV_CMD_NAV_WAYPOINT, la, lo, cruise)
        for la, lo in zip(r.lat_deg[1:-1], r.lon_deg[1:-1], strict=True)
    ]
    items.append(RouteItem(mavlink.MAV_CMD_NAV_LAND, r.lat_deg[-1], r.lon_deg[-1], 0.0))
    return items


def stack_mission(items: list[RouteItem], convention: Convention) -> list[RouteItem]:
    """The route in a flight stack's mission convention.

    ArduPilot: item 0 is home — overwritten by the autopilot with its home position and never flown —
    so the route starts at item 1; a QuadPlane takes off and lands with NAV_VTOL_TAKEOFF /
    NAV_VTOL_LAND (a plain NAV_TAKEOFF would be a fixed-wing take-off). PX4: no home item, the
    take-off is item 0 (its feasibility check refuses a mission whose first item is a waypoint at 0 m),
    and the landing is preceded by a waypoint above the destination: a PX4 multicopter descends
    *along* the leg towards a NAV_LAND at 0 m and touches down short of it (seen: 480 m before V2).
    """
    if convention == "px4":
        land = items[-1]
        above = RouteItem(mavlink.MAV_CMD_NAV_WAYPOINT, land.lat_deg, land.lon_deg, items[0].alt_m)
        return [*items[:-1], above, land]
    if convention == "ardupilot_vtol":
        swap = {mavlink.MAV_CMD_NAV_TAKEOFF: mavlink.MAV_CMD_NAV_VTOL_TAKEOFF,
                mavlink.MAV_CMD_NAV_LAND: mavlink.MAV_CMD_NAV_VTOL_LAND}  # fmt: skip
        items = [i._replace(command=swap.get(i.command, i.command)) for i in items]
    home = RouteItem(mavlink.MAV_CMD_NAV_WAYPOINT, items[0].lat_deg, items[0].lon_deg, 0.0)
    return [home, *items]


def item_message(mav: Any, seq: int, item: RouteItem, target: tuple[int, int] = (1, 1)) -> Any:
    return mav.mission_item_int_encode(
        *target,
        seq,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        item.command,
        0,
        1,
        0,
        0,
        0,
        math.nan,
        round(item.lat_deg * 1e7),
        round(item.lon_deg * 1e7),
        item.alt_m,
    )
