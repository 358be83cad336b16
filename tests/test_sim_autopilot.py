"""The SITL's autopilot (sans-IO) against what ArduCopter does with the commands a client may repeat."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from sim_vehicles.autopilot import Autopilot

DT = 0.05
CRUISE_M = 304.8


class Gcs:
    """Frames a ground station's messages as received (packed, then parsed), for ``Autopilot.handle``."""

    def __init__(self) -> None:
        self.tx = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.rx = M.MAVLink(None)

    def __call__(self, ap: Autopilot, msg) -> list:
        return ap.handle(self.rx.decode(bytearray(msg.pack(self.tx))), ap.now_s, "gcs")

    def command(self, ap: Autopilot, cmd: int, *params: float) -> int:
        p = [*params, *[0.0] * (7 - len(params))]
        out = self(ap, self.tx.command_long_encode(1, 1, cmd, 0, *p))
        return next(m.result for m in out if m.get_type() == "COMMAND_ACK")


def upload_route(gcs: Gcs, ap: Autopilot, route) -> None:
    """Home, a take-off to 1,000 ft over the route's start, then the route at 1,000 ft, as a user writes it."""
    rows = [(M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0.0), (M.MAV_CMD_NAV_TAKEOFF, route.lat_deg[0], route.lon_deg[0], CRUISE_M)]
    legs = zip(route.lat_deg[1:], route.lon_deg[1:], strict=True)
    rows += [(M.MAV_CMD_NAV_WAYPOINT, lat, lon, CRUISE_M) for lat, lon in legs]
    out = gcs(ap, gcs.tx.mission_count_encode(1, 1, len(rows), 0))
    for seq, (cmd, lat, lon, alt) in enumerate(rows):
        assert [m.seq for m in out if m.get_type() == "MISSION_REQUEST_INT"] == [seq]
        item = gcs.tx.mission_item_int_encode(
            1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, cmd, 0, 1, 0, 0, 0, math.nan,
            round(lat * 1e7), round(lon * 1e7), alt, 0,
        )  # fmt: skip
        out = gcs(ap, item)
    assert [m.type for m in out if m.get_type() == "MISSION_ACK"] == [M.MAV_MISSION_ACCEPTED]


def fly_until(ap: Autopilot, cond, limit_s: float) -> list[tuple[float, float, float]]:
    path = []
    for _ in range(round(limit_s / DT)):
        ap.step(DT)
        s = ap.vehicle.s
        path.append((s.x_m, s.y_m, s.z_m))
        if cond(s):
            return path
    raise AssertionError(f"not reached within {limit_s} s: {path[-1]}")


def auto_again(gcs: Gcs, ap: Autopilot) -> None:
    assert gcs.command(ap, M.MAV_CMD_DO_SET_MODE, 1, 3) == M.MAV_RESULT_ACCEPTED


def current_to_take_off(gcs: Gcs, ap: Autopilot) -> None:
    assert [m.seq for m in gcs(ap, gcs.tx.mission_set_current_encode(1, 1, 1))] == [1]  # MISSION_CURRENT


@pytest.mark.parametrize("again", [auto_again, current_to_take_off])
def test_a_take_off_repeated_in_the_climb_still_climbs_straight_up(islands, again) -> None:
    """MAVSDK's start_mission is a DO_SET_MODE, and a command whose ACK is late (a busy CI machine) is
    sent again: the SITL re-planned the mission in the air and flew the route climbing (here ~3 km along
    it at 1,000 ft; CI's MAVSDK flight saw 2.8-3.5 km below 1,000 ft). ArduCopter ignores a mode it is in
    (Copter::set_mode) and flies a take-off item straight up from where it is (ModeAuto::takeoff_start)."""
    ap = Autopilot(islands, "multicopter", M.MAVLink(None))
    gcs = Gcs()
    upload_route(gcs, ap, islands.geography.routes["route1"])
    assert gcs.command(ap, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert gcs.command(ap, M.MAV_CMD_DO_SET_MODE, 1, 3) == M.MAV_RESULT_ACCEPTED  # AUTO
    path = fly_until(ap, lambda s: s.z_m > 40.0, 60)
    again(gcs, ap)
    path += fly_until(ap, lambda s: s.z_m > CRUISE_M - 0.01, 120)
    x0, y0, _ = path[0]
    assert max(math.hypot(x - x0, y - y0) for x, y, _ in path) < 1.0
    path = fly_until(ap, lambda s: math.hypot(s.x_m - x0, s.y_m - y0) > 500.0, 120)  # then the route, at cruise
    assert min(z for _, _, z in path) > CRUISE_M - 1.0
