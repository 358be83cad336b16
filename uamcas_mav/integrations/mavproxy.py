"""A MAVProxy module that puts UAM-CAS's alerts on the operator's console.

MAVProxy's console shows STATUSTEXT only from the component it targets, the autopilot (1:1); the
CAS speaks as another component of the vehicle's system (1:196), so its alerts never reach a
MAVProxy operator on their own. MAVProxy does pass the target system's other messages to its
modules: this one prints every other component's STATUSTEXT, long ones put together from their
MAVLink 2 chunks, and each change of a COLLISION report; ``cas tracks`` lists the ADS-B traffic
with its distance (MAVProxy 1.8's ``adsb status`` counts it but fails on its per-track line: it
never computes the distance it prints). Load it with
``mavproxy.py --load-module uamcas_mav.integrations.mavproxy`` (or ``module load
uamcas_mav.integrations.mavproxy`` at the prompt); docs/gcs.md.
"""

from __future__ import annotations

import time
from typing import Any

from MAVProxy.modules.lib import mp_module
from pymavlink import mavutil

from uamcas_mav.geo.frame import geodesic_distance_m
from uamcas_mav.mavlink.statustext import TEXT_BYTES, reassemble

M = mavutil.mavlink
COLOURS = {M.MAV_SEVERITY_EMERGENCY: "red", M.MAV_SEVERITY_ALERT: "red", M.MAV_SEVERITY_CRITICAL: "red",
           M.MAV_SEVERITY_ERROR: "red", M.MAV_SEVERITY_WARNING: "orange"}  # fmt: skip
TRAFFIC_KEEP_S = 10.0  # wall seconds a track stays listed after its last report
THREAT = {M.MAV_COLLISION_THREAT_LEVEL_NONE: "none", M.MAV_COLLISION_THREAT_LEVEL_LOW: "low",
          M.MAV_COLLISION_THREAT_LEVEL_HIGH: "HIGH"}  # fmt: skip
ACTION = {M.MAV_COLLISION_ACTION_NONE: "none", M.MAV_COLLISION_ACTION_REPORT: "report",
          M.MAV_COLLISION_ACTION_ASCEND_OR_DESCEND: "climb/descend", M.MAV_COLLISION_ACTION_MOVE_HORIZONTALLY:
          "move horizontally", M.MAV_COLLISION_ACTION_MOVE_PERPENDICULAR: "move perpendicular",
          M.MAV_COLLISION_ACTION_RTL: "RTL", M.MAV_COLLISION_ACTION_HOVER: "hover"}  # fmt: skip


class UamcasModule(mp_module.MPModule):
    def __init__(self, mpstate: Any) -> None:
        super().__init__(mpstate, "uamcas", "UAM-CAS companion alerts on the console")
        self._chunks: dict[tuple[int, int, int], list[tuple[int, bytes]]] = {}
        self._collisions: dict[tuple[int, int, int], tuple[int, int]] = {}  # (sys, comp, id): (action, threat)
        self.shown: list[str] = []  # what the console was given, for a test or a script
        self._traffic: dict[int, tuple[float, Any]] = {}  # ICAO address: (heard at, the last ADSB_VEHICLE)
        self._own: Any = None  # the autopilot's last GLOBAL_POSITION_INT
        self.add_command("cas", self._cmd, "UAM-CAS companion", ["tracks"])

    def _cmd(self, args: list[str]) -> None:
        if args != ["tracks"]:
            print("usage: cas tracks")
            return
        now = time.monotonic()
        self._traffic = {k: v for k, v in self._traffic.items() if now - v[0] <= TRAFFIC_KEEP_S}
        print(f"CAS tracks: {len(self._traffic)}")
        for icao, (_, t) in sorted(self._traffic.items()):
            where = ""
            if self._own is not None:
                d = float(geodesic_distance_m(self._own.lat * 1e-7, self._own.lon * 1e-7, t.lat * 1e-7, t.lon * 1e-7))
                where = f" {d:.0f} m away, {(t.altitude - self._own.alt) / 1000.0:+.0f} m above"
            callsign = t.callsign if isinstance(t.callsign, str) else bytes(t.callsign).decode(errors="replace")
            print(f"  track {icao} {callsign.rstrip(chr(0))} emitter {t.emitter_type}{where}")

    def mavlink_packet(self, m: Any) -> None:
        kind = m.get_type()
        src = (m.get_srcSystem(), m.get_srcComponent())
        if kind == "ADSB_VEHICLE":
            self._traffic[m.ICAO_address] = (time.monotonic(), m)
        elif kind == "GLOBAL_POSITION_INT" and src[1] == M.MAV_COMP_ID_AUTOPILOT1:
            self._own = m
        if src[1] == self.target_component or src[1] == M.MAV_COMP_ID_AUTOPILOT1:
            return  # the autopilot's own: MAVProxy shows them already
        if kind == "STATUSTEXT":
            self._statustext(src, m)
        elif kind == "COLLISION":
            self._collision(src, m)

    def _statustext(self, src: tuple[int, int], m: Any) -> None:
        text = m.text.encode() if isinstance(m.text, str) else bytes(m.text)
        if getattr(m, "id", 0) == 0 or not hasattr(m, "chunk_seq"):
            self._show(src, text.decode(errors="replace"), m.severity)
            return
        key = (*src, m.id)
        parts = self._chunks.setdefault(key, [])
        parts.append((m.chunk_seq, text))
        if len(text) < TEXT_BYTES:  # the last chunk (a NUL cut it short)
            del self._chunks[key]
            self._show(src, reassemble(parts), m.severity)

    def _collision(self, src: tuple[int, int], m: Any) -> None:
        key, now = (*src, m.id), (m.action, m.threat_level)
        if self._collisions.get(key) == now:
            return
        self._collisions[key] = now
        text = (f"COLLISION track {m.id}: threat {THREAT.get(m.threat_level, m.threat_level)}, action "
                f"{ACTION.get(m.action, m.action)}, {m.horizontal_minimum_delta:.0f} m horizontally / "
                f"{m.altitude_minimum_delta:.0f} m vertically at closest")  # fmt: skip
        self._show(src, text, M.MAV_SEVERITY_WARNING if m.threat_level else M.MAV_SEVERITY_INFO)

    def _show(self, src: tuple[int, int], text: str, severity: int) -> None:
        line = f"CAS {src[0]}:{src[1]}: {text}"
        self.shown.append(line)
        self.mpstate.console.writeln(line, fg=COLOURS.get(severity, "black"))


def init(mpstate: Any) -> UamcasModule:
    return UamcasModule(mpstate)
