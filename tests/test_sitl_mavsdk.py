"""MAVSDK (the native binding, unchanged) flying the SITL over real UDP, SITL in its own process."""

from __future__ import annotations

import asyncio
import json
import math

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.mission_raw import MissionItem
from mavsdk.plugins.telemetry import FlightMode

from tests.sitl_process import free_udp_port, sitl_process
from uamcas_mav.geo.frame import geodesic_bearing_rad, geodesic_distance_m

NAV_TAKEOFF, NAV_WAYPOINT, NAV_LAND, FRAME_REL = 22, 16, 21, 6  # MAVLink numbers
CRUISE_M = 304.8


def route_items(route) -> list[MissionItem]:
    """ArduPilot's convention, as a user writes it with MissionRaw: item 0 is home (a waypoint at 0 m, which
    the autopilot replaces with its home and never flies), item 1 the take-off to 1,000 ft, then the route."""
    home = MissionItem(
        0, FRAME_REL, NAV_WAYPOINT, 0, 1, 0, 0, 0, math.nan,
        round(route.lat_deg[0] * 1e7), round(route.lon_deg[0] * 1e7), 0.0, 0,
    )  # fmt: skip
    items = [
        MissionItem(
            1,
            FRAME_REL,
            NAV_TAKEOFF,
            1,
            1,
            0,
            0,
            0,
            math.nan,
            round(route.lat_deg[0] * 1e7),
            round(route.lon_deg[0] * 1e7),
            CRUISE_M,
            0,
        )
    ]
    for k in range(1, len(route.lat_deg)):
        cmd = NAV_LAND if k == len(route.lat_deg) - 1 else NAV_WAYPOINT
        items.append(
            MissionItem(
                k + 1,
                FRAME_REL,
                cmd,
                0,
                1,
                0,
                0,
                0,
                math.nan,
                round(route.lat_deg[k] * 1e7),
                round(route.lon_deg[k] * 1e7),
                CRUISE_M if cmd == NAV_WAYPOINT else 0.0,
                0,
            )
        )
    return [home, *items]


async def wait_for(get, cond, timeout_s: float, what: str):
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    last = None
    while loop.time() < end:
        last = await get()
        if cond(last):
            return last
        await asyncio.sleep(0.1)
    raise AssertionError(f"{what}: not reached within {timeout_s} s (last: {last})")


class Positions:
    """Every position MAVSDK reports, recorded by a subscription in the background: a check on the
    flight reads what the vehicle did, not what the test happened to be awake for (a busy CI worker
    once read its 'climbing' sample 9 s of wall time late). What MAVSDK's socket loses while the process
    is held up is lost all the same: the climb is judged on the SITL's truth too."""

    def __init__(self, tel: TelemetryAsync) -> None:
        self.samples: list = []
        self._task = asyncio.create_task(self._record(tel))

    async def _record(self, tel: TelemetryAsync) -> None:
        async for p in tel.subscribe_position():
            self.samples.append(p)

    async def first(self, cond, timeout_s: float, what: str, since: int = 0):
        """The first sample from index ``since`` on that meets ``cond``, waiting for it to be recorded."""
        loop = asyncio.get_running_loop()
        end, seen = loop.time() + timeout_s, since
        while loop.time() < end:
            while seen < len(self.samples):
                p, seen = self.samples[seen], seen + 1
                if cond(p):
                    return p
            await asyncio.sleep(0.05)
        last = self.samples[-1] if self.samples else None
        raise AssertionError(f"{what}: not reached within {timeout_s} s (last: {last})")

    def stop(self) -> None:
        self._task.cancel()


@pytest.mark.slow(wall_s=28)
@pytest.mark.asyncio
async def test_mavsdk_mission_flight_goto_and_hold(islands, tmp_path) -> None:
    port = free_udp_port()
    truth = tmp_path / "truth.jsonl"
    route = islands.geography.routes["route1"]
    v1 = islands.geography.vertiports["V1"]
    with sitl_process(
        "--config",
        "multicopter",
        "--api",
        f"udpout:127.0.0.1:{port}",
        "--no-link",
        "gcs",
        "--no-link",
        "cas",
        "--speedup",
        "10",
        "--truth",
        str(truth),
    ) as proc:
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as sdk:
            await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await sdk.first_autopilot(20.0)
            assert system is not None
            tel, action, mission = TelemetryAsync(system), ActionAsync(system), MissionRawAsync(system)

            pos = await wait_for(tel.position, lambda p: math.isfinite(p.latitude_deg), 10, "position")
            assert pos.latitude_deg == pytest.approx(v1.lat_deg, abs=1e-6)
            assert pos.longitude_deg == pytest.approx(v1.lon_deg, abs=1e-6)
            assert pos.absolute_altitude_m == pytest.approx(v1.elevation_amsl_m, abs=0.5)

            items = route_items(route)
            await mission.upload_mission(items)
            downloaded = await mission.download_mission()
            assert [(i.command, i.x, i.y) for i in downloaded[1:]] == [(i.command, i.x, i.y) for i in items[1:]]
            home = downloaded[0]  # replaced by the home position, absolute altitude, as ArduPilot does
            assert (home.command, home.frame) == (NAV_WAYPOINT, 0) and home.z == pytest.approx(v1.elevation_amsl_m)

            track = Positions(tel)
            await action.arm()
            await mission.start_mission()
            # Vertical take-off to 1,000 ft above V1 (judged on the SITL's truth below) ...
            at_cruise = await track.first(lambda p: p.relative_altitude_m > CRUISE_M - 1.0, 60, "climb to 1,000 ft")
            climb = track.samples[: track.samples.index(at_cruise)]
            off = [geodesic_distance_m(v1.lat_deg, v1.lon_deg, p.latitude_deg, p.longitude_deg) for p in climb]
            assert max(off, default=0.0) < 5.0  # what MAVSDK saw of the climb agrees
            # ... then along the first leg of the route.
            moved = await track.first(
                lambda p: geodesic_distance_m(v1.lat_deg, v1.lon_deg, p.latitude_deg, p.longitude_deg) > 2000.0,
                30,
                "2 km along the route",
            )
            bearing = geodesic_bearing_rad(v1.lat_deg, v1.lon_deg, moved.latitude_deg, moved.longitude_deg)
            assert abs(math.remainder(float(bearing) - route.first_leg_bearing_rad, 2 * math.pi)) < math.radians(5)
            assert moved.relative_altitude_m == pytest.approx(CRUISE_M, abs=1.0)
            progress = await mission.mission_progress()
            assert progress.total == len(items) and progress.current >= 1

            # Action.goto_location, then hold.
            target_lat, target_lon = moved.latitude_deg + 0.01, moved.longitude_deg
            since = len(track.samples)
            await action.goto_location(target_lat, target_lon, v1.elevation_amsl_m + 250.0, math.nan)
            near = await track.first(
                lambda p: geodesic_distance_m(p.latitude_deg, p.longitude_deg, target_lat, target_lon) < 10.0,
                30,
                "goto_location",
                since,
            )
            assert near.absolute_altitude_m == pytest.approx(v1.elevation_amsl_m + 250.0, abs=2.0)
            await action.hold()
            await asyncio.sleep(1.0)  # 10 s of sim time to brake to a hover
            a = await tel.position()
            await asyncio.sleep(1.0)
            b = await tel.position()
            assert geodesic_distance_m(a.latitude_deg, a.longitude_deg, b.latitude_deg, b.longitude_deg) < 1.0
            assert await tel.flight_mode() == FlightMode.HOLD
            track.stop()
        assert proc.poll() is None
    # What the vehicle did, whatever MAVSDK saw of it: straight up over V1. (On a busy CI machine the
    # SITL flew the route climbing, 2.8-3.5 km along it below 1,000 ft: a DO_SET_MODE AUTO repeated in
    # the climb, as MAVSDK's command sender repeats one whose ACK is late, re-planned the mission in the
    # air; tests/test_sim_autopilot.py.)
    x0, y0, z0 = islands.geography.frame.point_to_local(v1.lat_deg, v1.lon_deg, v1.elevation_amsl_m)
    own = [json.loads(line)["own"] for line in truth.read_text().splitlines()]
    top = next(k for k, (_, _, z) in enumerate(own) if z - z0 > CRUISE_M - 1.0)
    rising = [(x, y, z) for x, y, z in own[:top] if z - z0 > 1.0]
    assert rising[0][2] - z0 < 10.0 and len(rising) > 50  # the whole climb was sampled
    assert max(math.hypot(x - x0, y - y0) for x, y, _ in rising) < 5.0
