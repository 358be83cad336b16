"""The simulated flight stack: ArduPilot-numbered modes, arming, commands, missions, parameters,
guided targets and telemetry streams, over one ``Ownship``. Sans-IO: ``handle(msg, now, link)``
returns the messages to send, ``due(now, link)`` the stream messages due on a link and ``build``
makes one; the SITL runner owns the sockets and the clock.

Streams are per link, as on ArduPilot's serial ports: a *stock* link (the CAS link) sends
HEARTBEAT only until a client asks with SET_MESSAGE_INTERVAL or REQUEST_DATA_STREAM; the GCS and
API links stream the default set. EXTENDED_SYS_STATE is in the default set of the GCS and API links
(MAVSDK and GCSs ask for it anyway); on a stock link it, like ADSB_VEHICLE, comes only on request.

Every COMMAND_LONG / COMMAND_INT addressed to this vehicle is answered with a COMMAND_ACK
(MAV_RESULT_UNSUPPORTED for the ones it does not implement); commands for another system are
not answered (they are someone else's) and are counted.
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_vehicles.flightmodes import ModeTable, table_for
from sim_vehicles.mission import MissionItem, MissionStore
from sim_vehicles.ownship import Ownship
from uamcas_mav.islands import Islands

M = mavlink
CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
#: Default stream rates (Hz), SPEC section 5: position 10 Hz, heartbeat 1 Hz.
DEFAULT_RATES_HZ = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
}
STOCK_RATES_HZ = {M.MAVLINK_MSG_ID_HEARTBEAT: 1.0}
#: Messages a client may ask for beyond the default set (ADSB_VEHICLE: the sensor's reports, forwarded)
REQUESTABLE = frozenset(DEFAULT_RATES_HZ) | {M.MAVLINK_MSG_ID_ADSB_VEHICLE}
#: the 10 Hz streams, framed from their arguments (``Autopilot.build_args``)
STREAM_CLASSES = {
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: M.MAVLink_global_position_int_message,
    M.MAVLINK_MSG_ID_ATTITUDE: M.MAVLink_attitude_message,
}
#: REQUEST_DATA_STREAM groups, as ArduPilot groups its streams (GCS_MAVLink: STREAM_POSITION, ...)
DATA_STREAMS = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (
        M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_GPS_RAW_INT, M.MAVLINK_MSG_ID_MISSION_CURRENT,
    ),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
}  # fmt: skip
DATA_STREAMS[M.MAV_DATA_STREAM_ALL] = tuple(m for group in DATA_STREAMS.values() for m in group)
FORCE_DISARM = 21196
#: what ``handle`` acts on (changes the autopilot or replies to); anything else it only counts
ACTS_ON = frozenset({
    "COMMAND_LONG", "COMMAND_INT", "REQUEST_DATA_STREAM", "SET_MODE", "SET_POSITION_TARGET_GLOBAL_INT",
    "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET",
})  # fmt: skip


def acts_on(msg_type: str) -> bool:
    """Whether ``Autopilot.handle`` can change the autopilot or reply for this message type (the lockstep's
    speculative step stands only if what arrived could not): the mission protocol's too."""
    return msg_type in ACTS_ON or msg_type.startswith("MISSION_")


class Autopilot:
    def __init__(self, islands: Islands, configuration: str, mav: Any, *, system: int = 1, component: int = 1) -> None:
        geo = islands.geography
        self.islands = islands
        self.config = islands.configurations[configuration]
        self.modes: ModeTable = table_for(self.config.winged)
        self.mav = mav
        self.system, self.component = system, component
        self.frame = geo.frame
        self.home = (geo.frame.origin_lat_deg, geo.frame.origin_lon_deg, geo.frame.origin_alt_amsl_m)
        v1 = geo.routes[next(iter(geo.routes))].xy_m[0]
        self.vehicle = Ownship(self.config, np.array([v1, (v1[0], v1[1] + 1.0)]), geo.cruise_altitude_m)
        self.mode = self.modes.initial
        self.armed = False
        self.deny_modes: set[int] = set()  # fault injection (``--deny-mode``): modes it refuses to enter
        self.mission = MissionStore(mav)
        self.mission.home = self.home
        self._planned_version = -1
        self._route_items: list[int] = []  # mission seq of each route point after the start
        self.params: dict[str, float] = {
            "SYSID_THISMAV": float(system),
            "Q_ENABLE": 1.0 if self.config.winged else 0.0,
            "Q_MAV_TYPE": float(self.config.mav_type) if self.config.winged else 0.0,
            "FRAME_CLASS": 0.0 if self.config.winged else 12.0,  # 12: dodecahexa
            "WPNAV_SPEED": self.config.cruise_m_s * 100.0,
            "WPNAV_SPEED_UP": self.config.climb_m_s * 100.0,
            "WPNAV_SPEED_DN": self.config.descent_m_s * 100.0,
            "Q_WP_SPEED_UP": self.config.climb_m_s * 100.0,
            "Q_WP_SPEED_DN": self.config.descent_m_s * 100.0,
            "AIRSPEED_CRUISE": self.config.cruise_m_s,
            "RTL_ALT": geo.cruise_altitude_m * 100.0,
            "ADSB_ENABLE": 1.0,
        }
        self._intervals: dict[str, dict[int, float]] = {}  # link -> message id -> interval (s)
        self._next_due: dict[str, dict[int, float]] = {}
        self._soonest: dict[str, float] = {}  # link -> the earliest next_due: most steps have nothing due
        self.stats: Counter[str] = Counter()
        self.now_s = 0.0
        self._geodetic_key: tuple[float, float, float] | None = None
        self._geodetic = self.home

    def add_link(self, name: str, stock: bool) -> None:
        rates = STOCK_RATES_HZ if stock else DEFAULT_RATES_HZ
        self._intervals[name] = {k: 1.0 / v for k, v in rates.items()}
        self._next_due[name] = dict.fromkeys(self._intervals[name], 0.0)
        self._soonest[name] = 0.0

    def wants(self, link: str, msg_id: int) -> bool:
        """Is this message streamed on the link (the sensor's ADSB_VEHICLE asks this)."""
        return msg_id in self._intervals.get(link, {})

    # ------------------------------------------------------------------ state
    @property
    def mode_name(self) -> str:
        return self.modes.name(self.mode)

    @property
    def behaviour(self) -> str:
        return self.modes.modes[self.mode][1]

    @property
    def landed(self) -> bool:
        return self.vehicle.mode == "landed"

    def geodetic(self) -> tuple[float, float, float]:
        """(lat, lon, alt AMSL) of the vehicle, computed once per step however many messages need it."""
        s = self.vehicle.s
        key = (s.x_m, s.y_m, s.z_m)
        if self._geodetic_key != key:
            self._geodetic_key, self._geodetic = key, self.frame.point_to_geodetic(*key)
        return self._geodetic

    def _local(self, lat: float, lon: float, alt: float, frame: int) -> tuple[float, float, float]:
        x, y, _ = self.frame.to_local(lat, lon, 0.0)
        z = alt - self.home[2] if frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT) else alt
        return float(x), float(y), z

    # ------------------------------------------------------------------ physics
    def step(self, dt_s: float) -> None:
        was_landed = self.landed
        self.vehicle.step(dt_s)
        self.now_s = self.vehicle.s.t_s
        if self.landed and not was_landed:
            self.armed = False  # ArduPilot disarms after landing
            self.mode = self.modes.initial if self.behaviour != "auto" else self.mode
        if self.behaviour == "auto" and self.armed and self.mission.version != self._planned_version:
            self._plan_mission()

    # ------------------------------------------------------------------ input
    def handle(self, msg: Any, now_s: float, link: str = "") -> list[Any]:
        t = msg.get_type()
        target = getattr(msg, "target_system", None)
        if target not in (None, 0, self.system):
            self.stats["other_system"] += 1
            return []
        if not acts_on(t):
            if t != "HEARTBEAT":
                self.stats[f"ignored_{t}"] += 1
            return []
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            return self._command(msg, t == "COMMAND_INT", link)
        if t == "REQUEST_DATA_STREAM":
            self._data_stream(link, int(msg.req_stream_id), int(msg.req_message_rate), bool(msg.start_stop))
            return []  # no ACK in this protocol
        if t.startswith("MISSION_"):
            out = self.mission.handle(msg, now_s)
            if t == "MISSION_SET_CURRENT" and self.behaviour == "auto":
                self._planned_version = -1
            return out
        if t == "SET_MODE":
            self._set_mode(int(msg.custom_mode))
            return []
        if t == "SET_POSITION_TARGET_GLOBAL_INT":
            return self._position_target(msg)
        return self._param(msg)  # PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET

    def _ack(self, msg: Any, command: int, result: int) -> Any:
        return self.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())

    def _command(self, msg: Any, is_int: bool, link: str) -> list[Any]:
        cmd = int(msg.command)
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if is_int:
            x, y, z, frame = msg.x * 1e-7, msg.y * 1e-7, msg.z, msg.frame
        else:
            x, y, z, frame = msg.param5, msg.param6, msg.param7, M.MAV_FRAME_GLOBAL
        handler = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: lambda: self._arm(p[0] > 0.5, int(p[1]) == FORCE_DISARM),
            M.MAV_CMD_DO_SET_MODE: lambda: self._set_mode(int(p[1])),
            M.MAV_CMD_NAV_TAKEOFF: lambda: self._takeoff(z),
            M.MAV_CMD_NAV_VTOL_TAKEOFF: lambda: self._takeoff(z),
            M.MAV_CMD_MISSION_START: lambda: self._mission_start(int(p[0])),
            M.MAV_CMD_DO_SET_MISSION_CURRENT: lambda: self._set_current(int(p[0])),
            M.MAV_CMD_DO_REPOSITION: lambda: self._reposition(x, y, z, frame, p[0]),
            M.MAV_CMD_DO_CHANGE_SPEED: lambda: self._change_speed(p[1]),
            M.MAV_CMD_NAV_LOITER_UNLIM: lambda: self._set_mode(self.modes.hold),
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda: self._set_mode(self.modes.rtl),
            M.MAV_CMD_NAV_LAND: lambda: self._set_mode(self.modes.land),
            M.MAV_CMD_NAV_VTOL_LAND: lambda: self._set_mode(self.modes.land),
            M.MAV_CMD_SET_MESSAGE_INTERVAL: lambda: self._set_interval(link, int(p[0]), p[1]),
            M.MAV_CMD_REQUEST_MESSAGE: lambda: self._request_message(int(p[0])),
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda: self._request_message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
            M.MAV_CMD_GET_HOME_POSITION: lambda: self._request_message(M.MAVLINK_MSG_ID_HOME_POSITION),
        }.get(cmd)
        if handler is None:
            self.stats["unsupported_command"] += 1
            return [self._ack(msg, cmd, M.MAV_RESULT_UNSUPPORTED)]
        result, extra = handler()
        return [self._ack(msg, cmd, result), *extra]

    # ------------------------------------------------------------------ commands (each returns result, extras)

    def _arm(self, arm: bool, force: bool) -> tuple[int, list[Any]]:
        if arm:
            if not self.landed and not self.armed:
                return M.MAV_RESULT_DENIED, []
            self.armed = True
            return M.MAV_RESULT_ACCEPTED, []
        if not self.landed and not force:
            return M.MAV_RESULT_DENIED, []  # no disarming in the air
        self.armed = False
        return M.MAV_RESULT_ACCEPTED, []

    def _set_mode(self, number: int) -> tuple[int, list[Any]]:
        if number not in self.modes.modes or number in self.deny_modes:
            self.stats["mode_denied"] += 1
            return M.MAV_RESULT_DENIED, []
        if number == self.mode and not self.landed:
            # ArduCopter's set_mode: the mode it is in is accepted and changes nothing (no restart of the
            # mission, no new hold). A client that re-sends DO_SET_MODE when its ACK is late (as MAVSDK's
            # command sender retries) must not re-plan a take-off that has begun.
            self.stats["mode_unchanged"] += 1
            return M.MAV_RESULT_ACCEPTED, []
        self.mode = number
        b = self.behaviour
        v = self.vehicle
        if b == "hold" and not self.landed:
            v.hover()
        elif b == "guided" and not self.landed:
            v.hover()  # GUIDED starts by holding position, like ArduPilot
        elif b == "land" and not self.landed:
            v.land_here(self._ground_z(v.s.x_m, v.s.y_m))
        elif b == "rtl" and not self.landed:
            v.goto(0.0, 0.0, 0.0)
        elif b == "auto":
            self._planned_version = -1  # plan at the next step, when armed
        return M.MAV_RESULT_ACCEPTED, []

    def _takeoff(self, alt_m: float) -> tuple[int, list[Any]]:
        if not (self.armed and self.landed and self.behaviour == "guided") or not math.isfinite(alt_m) or alt_m <= 0:
            return M.MAV_RESULT_DENIED, []
        self.vehicle.cruise_alt_m = alt_m
        self.vehicle.depart(self.now_s, then="hover")
        return M.MAV_RESULT_ACCEPTED, []

    def _mission_start(self, first: int) -> tuple[int, list[Any]]:
        if len(self.mission.items) < 2 or not self.armed:
            return M.MAV_RESULT_DENIED, []  # item 0 is home: a mission of home alone has nothing to fly
        self.mission.set_current(min(max(first, 1), len(self.mission.items) - 1))
        self._set_mode(self.modes.auto)
        return M.MAV_RESULT_ACCEPTED, []

    def _set_current(self, seq: int) -> tuple[int, list[Any]]:
        if not 0 <= seq < len(self.mission.items) or len(self.mission.items) < 2:
            return M.MAV_RESULT_DENIED, []
        return M.MAV_RESULT_ACCEPTED, self.mission.set_current(max(seq, 1))  # home (0) is never flown

    def _reposition(self, lat: float, lon: float, alt: float, frame: int, speed: float) -> tuple[int, list[Any]]:
        if self.landed or not (math.isfinite(lat) and math.isfinite(lon)) or abs(lat) > 90 or abs(lon) > 180:
            return M.MAV_RESULT_DENIED, []
        if self.modes.guided in self.deny_modes:
            self.stats["mode_denied"] += 1
            return M.MAV_RESULT_DENIED, []  # repositioning means switching to GUIDED
        self.mode = self.modes.guided
        x, y, z = self._local(lat, lon, alt, frame)
        if math.isfinite(speed) and speed > 0:
            self.vehicle.speed_limit_m_s = speed
        self.vehicle.goto(x, y, None, z if math.isfinite(alt) else None)
        return M.MAV_RESULT_ACCEPTED, []

    def _change_speed(self, speed: float) -> tuple[int, list[Any]]:
        if not math.isfinite(speed) or speed < -2:
            return M.MAV_RESULT_DENIED, []
        self.vehicle.speed_limit_m_s = None if speed < 0 else speed  # -1: back to the default
        return M.MAV_RESULT_ACCEPTED, []

    def _set_interval(self, link: str, msg_id: int, interval_us: float) -> tuple[int, list[Any]]:
        if msg_id not in REQUESTABLE or link not in self._intervals:
            return M.MAV_RESULT_DENIED, []
        intervals = self._intervals[link]
        if interval_us == -1:
            intervals.pop(msg_id, None)
        elif interval_us == 0:
            intervals[msg_id] = 1.0 / DEFAULT_RATES_HZ.get(msg_id, 10.0)
        elif interval_us > 0:
            intervals[msg_id] = interval_us / 1e6
        else:
            return M.MAV_RESULT_DENIED, []
        self._next_due[link][msg_id] = self._soonest[link] = self.now_s
        return M.MAV_RESULT_ACCEPTED, []

    def _data_stream(self, link: str, group: int, rate_hz: int, start: bool) -> None:
        if link not in self._intervals or group not in DATA_STREAMS:
            self.stats["data_stream_unknown"] += 1
            return
        for msg_id in DATA_STREAMS[group]:
            if start and rate_hz > 0:
                self._intervals[link][msg_id] = 1.0 / rate_hz
                self._next_due[link][msg_id] = self._soonest[link] = self.now_s
            else:
                self._intervals[link].pop(msg_id, None)

    def _request_message(self, msg_id: int) -> tuple[int, list[Any]]:
        msg = self.build(msg_id)
        if msg is None:
            return M.MAV_RESULT_UNSUPPORTED, []
        return M.MAV_RESULT_ACCEPTED, [msg]

    def _position_target(self, msg: Any) -> list[Any]:
        if self.behaviour != "guided" or self.landed:
            self.stats["position_target_not_guided"] += 1
            return []
        lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
        if not (math.isfinite(msg.alt) and abs(lat) <= 90 and abs(lon) <= 180) or msg.type_mask & 0b111 == 0b111:
            self.stats["position_target_rejected"] += 1
            return []
        x, y, z = self._local(lat, lon, msg.alt, msg.coordinate_frame)
        self.vehicle.goto(x, y, None, z)
        return []

    def _param(self, msg: Any) -> list[Any]:
        names = list(self.params)
        t = msg.get_type()
        if t == "PARAM_REQUEST_LIST":
            return [self._param_value(n) for n in names]
        pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        pid = pid.rstrip("\x00")
        if t == "PARAM_REQUEST_READ":
            if msg.param_index >= 0:
                return [self._param_value(names[msg.param_index])] if msg.param_index < len(names) else []
            return [self._param_value(pid)] if pid in self.params else []
        if pid in self.params and math.isfinite(msg.param_value):
            self.params[pid] = float(msg.param_value)
            return [self._param_value(pid)]
        self.stats["param_set_rejected"] += 1
        return []

    def _param_value(self, name: str) -> Any:
        names = list(self.params)
        return self.mav.param_value_encode(
            name.encode(), self.params[name], M.MAV_PARAM_TYPE_REAL32, len(names), names.index(name)
        )

    # ------------------------------------------------------------------ missions
    def _plan_mission(self) -> None:
        """Turn the stored mission from the current item into the ownship's route."""
        self._planned_version = self.mission.version
        points: list[tuple[float, float]] = []
        self._route_items = []
        alt = None
        land = False
        to_fly = self.mission.items[max(self.mission.current, 1) :]  # item 0 is home, never flown
        takeoff_first = bool(to_fly) and to_fly[0].command in (M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_VTOL_TAKEOFF)
        for item in to_fly:
            if item.command in (M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_VTOL_TAKEOFF):
                alt = item.alt_m if alt is None else alt
            elif item.command in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_VTOL_LAND):
                x, y, z = self._item_local(item)
                if item.command == M.MAV_CMD_NAV_WAYPOINT:
                    alt = z if alt is None else alt
                if math.hypot(x - self.vehicle.s.x_m, y - self.vehicle.s.y_m) > 1.0 or not points:
                    points.append((x, y))
                    self._route_items.append(item.seq)
                if item.command != M.MAV_CMD_NAV_WAYPOINT:
                    land = True
                    break
        if not points:
            self.vehicle.hover()
            return
        v = self.vehicle
        end = points[-1]
        v.set_route(
            np.array(points),
            alt if alt is not None else self.islands.geography.cruise_altitude_m,
            self._ground_z(*end) if land else math.nan,
        )
        if self.landed or (takeoff_first and v.s.z_m < v.cruise_alt_m - 0.01):
            v.depart(self.now_s)  # in the air too: a take-off item climbs straight up from where it is (ArduCopter)
        else:
            v.resume()
            v.target_alt_m = v.cruise_alt_m

    def _ground_z(self, x_m: float, y_m: float) -> float:
        """Ground height in the frame: a vertiport's elevation within 300 m of the point, else V1's."""
        geo = self.islands.geography
        d = np.hypot(geo.vertiport_xy_m[:, 0] - x_m, geo.vertiport_xy_m[:, 1] - y_m)
        k = int(np.argmin(d))
        if d[k] > 300.0:
            return 0.0
        return list(geo.vertiports.values())[k].elevation_amsl_m - self.home[2]

    def _item_local(self, item: MissionItem) -> tuple[float, float, float]:
        if item.lat_deg == 0.0 and item.lon_deg == 0.0:
            return self.vehicle.s.x_m, self.vehicle.s.y_m, item.alt_m
        return self._local(item.lat_deg, item.lon_deg, item.alt_m, item.frame)

    def mission_seq(self) -> int:
        """The mission item being flown, from the ownship's route progress."""
        if self.behaviour == "auto" and self._route_items and self.vehicle.mode in ("route", "offset"):
            k = min(self.vehicle.wp - 1, len(self._route_items) - 1)
            self.mission.current = self._route_items[k]
        return self.mission.current

    # ------------------------------------------------------------------ telemetry
    def due(self, now_s: float, link: str) -> list[int]:
        """The stream messages due on a link now (built once per step by the runner, however many links).

        A stream starts when asked for, then keeps to its rate's grid of sim time (a 10 Hz stream at
        whole tenths of a second): streams of related rates and the sensor's sweeps go out in the
        same steps, so a lockstep companion is woken at 10 Hz, not at 20 by two streams out of phase."""
        now = now_s + 1e-9
        if now < self._soonest[link]:
            return []
        out = []
        next_due = self._next_due[link]
        soonest = math.inf
        for msg_id, interval in self._intervals[link].items():
            if msg_id == M.MAVLINK_MSG_ID_ADSB_VEHICLE:
                continue  # forwarded per sensor sweep by the runner
            due = next_due.get(msg_id, 0.0)
            if now >= due:
                next_due[msg_id] = due = (math.floor(now / interval) + 1) * interval
                out.append(msg_id)
            soonest = min(soonest, due)
        self._soonest[link] = soonest
        return out

    def build_args(self, msg_id: int) -> tuple | None:
        """The constructor arguments of a 10 Hz stream's message (``STREAM_CLASSES``), for the runner to
        frame without building it (``Codec.encode_args``); None for the others (``build``)."""
        s = self.vehicle.s
        if msg_id == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, alt = self.geodetic()
            ve, vn = s.speed_m_s * math.sin(s.course_rad), s.speed_m_s * math.cos(s.course_rad)
            return (
                int(self.now_s * 1000) & 0xFFFFFFFF,
                round(lat * 1e7),
                round(lon * 1e7),
                round(alt * 1000),
                round(s.z_m * 1000),
                round(vn * 100),
                round(ve * 100),
                round(-s.vz_m_s * 100),
                round(math.degrees(s.course_rad) * 100) % 36000,
            )
        if msg_id == M.MAVLINK_MSG_ID_ATTITUDE:
            yaw = float(math.remainder(s.course_rad, 2 * math.pi))
            return int(self.now_s * 1000) & 0xFFFFFFFF, 0.0, 0.0, yaw, 0, 0, 0
        return None

    def build(self, msg_id: int) -> Any | None:
        args = self.build_args(msg_id)
        if args is not None:
            return STREAM_CLASSES[msg_id](*args)
        mav, s, now = self.mav, self.vehicle.s, self.now_s
        boot_ms = int(now * 1000) & 0xFFFFFFFF
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED if self.behaviour in ("guided", "auto") else 0
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
            status = M.MAV_STATE_ACTIVE if self.armed and not self.landed else M.MAV_STATE_STANDBY
            return mav.heartbeat_encode(self.config.mav_type, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.mode, status)
        lat, lon, alt = self.geodetic()
        if msg_id == M.MAVLINK_MSG_ID_VFR_HUD:
            return mav.vfr_hud_encode(
                s.speed_m_s,
                s.speed_m_s,
                round(math.degrees(s.course_rad)) % 360,
                50 if self.armed else 0,
                alt,
                s.vz_m_s,
            )
        if msg_id == M.MAVLINK_MSG_ID_GPS_RAW_INT:
            return mav.gps_raw_int_encode(
                int(now * 1e6),
                M.GPS_FIX_TYPE_3D_FIX,
                round(lat * 1e7),
                round(lon * 1e7),
                round(alt * 1000),
                80,
                120,
                round(s.speed_m_s * 100),
                round(math.degrees(s.course_rad) * 100) % 36000,
                18,
            )
        if msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            sensors = (
                M.MAV_SYS_STATUS_SENSOR_3D_GYRO
                | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                | M.MAV_SYS_STATUS_SENSOR_3D_MAG
                | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                | M.MAV_SYS_STATUS_SENSOR_GPS
            )
            # ArduPilot sets the geofence's health bit whenever no fence has failed, present or not: a
            # GCS reads a clear bit as a breach (MAVProxy's fence module says "fence breach")
            health = sensors | M.MAV_SYS_STATUS_GEOFENCE
            return mav.sys_status_encode(sensors, sensors, health, 200, 48000, 1000, 90, 0, 0, 0, 0, 0, 0)
        if msg_id == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            v = self.vehicle.mode
            landed = {
                "landed": M.MAV_LANDED_STATE_ON_GROUND,
                "takeoff": M.MAV_LANDED_STATE_TAKEOFF,
                "land": M.MAV_LANDED_STATE_LANDING,
            }.get(v, M.MAV_LANDED_STATE_IN_AIR)
            vtol = M.MAV_VTOL_STATE_UNDEFINED
            if self.config.winged:
                vtol = (
                    M.MAV_VTOL_STATE_FW
                    if s.speed_m_s > 2 * self.islands.configurations.hover_speed_m_s
                    else M.MAV_VTOL_STATE_MC
                )
            return mav.extended_sys_state_encode(vtol, landed)
        if msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
            h = self.home
            return mav.home_position_encode(
                round(h[0] * 1e7), round(h[1] * 1e7), round(h[2] * 1000), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0, int(now * 1e6)
            )
        if msg_id == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            return mav.mission_current_encode(self.mission_seq(), max(len(self.mission.items) - 1, 0))
        if msg_id == M.MAVLINK_MSG_ID_SYSTEM_TIME:
            return mav.system_time_encode(0, boot_ms)  # no wall clock in the simulation: unix time unknown
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return mav.autopilot_version_encode(
                CAPABILITIES, 0x04050000, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x1209, 0x5741, self.system, [0] * 18
            )
        return None
