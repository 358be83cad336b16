"""Everything the daemon says, from one place: MAVLink messages to the autopilot link (queued: in
lockstep they leave before the TIMESYNC answer, free-running at once), the events (events.jsonl, a line
as each happens: ``tail -f``, and a ``kill -9`` loses none), MQTT events, STATUSTEXT (a long one as
MAVLink 2 chunks) and COLLISION per threat at 1 Hz. The daemon's parts return what happened; the
composition root (``daemon/app.py``) says it here. Its files and publisher are opened by ``run``."""

from __future__ import annotations

import json
import logging
import math
from collections import Counter
from collections.abc import Iterable
from typing import IO, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.core.airborne import StepResult
from uamcas_mav.core.outputs import Alert, AlertLevel
from uamcas_mav.core.phases import PhaseChange
from uamcas_mav.daemon.inputs import OwnTracker
from uamcas_mav.geo.frame import Frame
from uamcas_mav.islands.configurations import WARNING
from uamcas_mav.mavlink.link import Link
from uamcas_mav.mavlink.statustext import statustext_chunks
from uamcas_mav.mqtt.publisher import MqttPublisher

M = mavlink
_log = logging.getLogger("uamcas.daemon")
SEVERITY = {
    AlertLevel.INFO: M.MAV_SEVERITY_INFO,
    AlertLevel.CAUTION: M.MAV_SEVERITY_WARNING,
    AlertLevel.WARNING: M.MAV_SEVERITY_CRITICAL,
    AlertLevel.COLLISION: M.MAV_SEVERITY_EMERGENCY,
    AlertLevel.DEGRADED: M.MAV_SEVERITY_ERROR,
}


class Output:
    def __init__(self, mav: mavlink.MAVLink, *, at_once: bool, stats: Counter[str]) -> None:
        self.mav = mav  # builds the messages: the companion's ids
        self.at_once = at_once  # free-running: ``flush_free`` sends; lockstep: the step's answer does
        self.stats = stats  # the daemon's (events counted there: stats.json's daemon.events)
        self.outbox: list[Any] = []
        self.link: Link | None = None
        self.events_out: IO[str] | None = None
        self.mqtt: MqttPublisher | None = None
        self._text_id = 0  # the last long STATUSTEXT's id (its chunks share it)
        self._last_collision_report: dict[int, float] = {}
        self._last_state_s = -math.inf

    def send(self, msg: Any) -> None:
        """Queue a message. Lockstep: the queue goes out before the TIMESYNC answer (sending from a
        reply would let the wall clock pick the sim step that handles it); free-running: at once."""
        self.outbox.append(msg)

    def flush(self) -> None:
        if self.link is not None:
            for out in self.outbox:
                self.link.send(out)
        self.outbox.clear()

    def flush_free(self) -> None:
        if self.at_once:
            self.flush()

    def event(self, t_s: float, phase: str, action: str, track: int | None, detail: str = "", **extra: Any) -> None:
        e = {"t_s": round(t_s, 3), "phase": phase, "action": action, "track": track, "detail": detail, **extra}
        self.stats["events"] += 1  # kept in events.jsonl, not in memory: a day's flight would grow it
        if self.events_out is not None:
            self.events_out.write(json.dumps(e) + "\n")
        _log.info("t=%.1f %s %s %s", t_s, phase, action, detail)

    def publish(self, kind: str, t_s: float, data: dict[str, Any]) -> None:
        if self.mqtt is not None:
            self.mqtt.event(kind, t_s, data)

    def statustext(self, severity: int, text: str) -> None:
        """One STATUSTEXT, or a long text as MAVLink 2 chunks (``id`` and ``chunk_seq``) instead of cut at
        50 bytes: a GCS that reassembles them (QGroundControl) shows the whole alert."""
        chunks = statustext_chunks(text)
        text_id = 0  # a single STATUSTEXT: shown at once
        if len(chunks) > 1:
            self._text_id = text_id = self._text_id % 0xFFFF + 1  # 1..65535, the same for every chunk
        for seq, chunk in enumerate(chunks):
            self.send(self.mav.statustext_encode(severity, chunk, text_id, seq))

    def collisions(self, threats: dict[int, tuple[int, float, float]], now_s: float, moving: bool) -> None:
        """COLLISION (#247) for each track inside its caution envelope or worse, at 1 Hz per threat;
        ``moving``: the CAS is manoeuvring (else it only reports)."""
        for tid in [t for t in self._last_collision_report if t not in threats]:
            del self._last_collision_report[tid]
        for tid, (level, horizontal_m, vertical_m) in threats.items():
            if now_s - self._last_collision_report.get(tid, -math.inf) < 1.0:
                continue
            self._last_collision_report[tid] = now_s
            threat = M.MAV_COLLISION_THREAT_LEVEL_HIGH if level >= WARNING else M.MAV_COLLISION_THREAT_LEVEL_LOW
            action = M.MAV_COLLISION_ACTION_MOVE_HORIZONTALLY if moving else M.MAV_COLLISION_ACTION_REPORT
            self.send(self.mav.collision_encode(M.MAV_COLLISION_SRC_ADSB, tid, action, threat, 0.0, vertical_m,
                                                horizontal_m))  # fmt: skip

    def phase_changes(self, changes: Iterable[PhaseChange]) -> None:
        """The engine's phase changes: an event and an MQTT ``phase`` each."""
        for ch in changes:
            self.event(ch.t_s, ch.target.value, f"phase {ch.source.value} -> {ch.target.value}", ch.track_id, ch.reason)
            self.publish(
                "phase", ch.t_s, {"from": ch.source.value, "to": ch.target.value, "reason": ch.reason,
                                  "track": ch.track_id},
            )  # fmt: skip

    def alerts(self, alerts: Iterable[Alert]) -> None:
        """The engine's alerts: a STATUSTEXT at their severity and an MQTT ``alert`` each."""
        for a in alerts:
            self.statustext(SEVERITY[a.level], f"UAM-CAS {a.level.name}: {a.reason}")
            self.publish("alert", a.t_s, {"level": a.level.name, "reason": a.reason, "track": a.track_id})

    def state_due(self, now_s: float) -> bool:
        return self.mqtt is not None and now_s - self._last_state_s >= 1.0

    def state(self, now_s: float, result: StepResult, o: OwnTracker, frame: Frame, mode: str,
              threats: dict[int, tuple[int, float, float]]) -> None:  # fmt: skip
        """MQTT ``state`` and ``tracks`` (``state_due``: at 1 Hz, with a broker)."""
        self._last_state_s = now_s
        lat, lon, alt = frame.point_to_geodetic(o.x_m, o.y_m, o.z_m)
        self.publish(
            "state", now_s, {"lat_deg": lat, "lon_deg": lon, "alt_amsl_m": alt, "ve_m_s": o.ve, "vn_m_s": o.vn,
                             "vu_m_s": o.vu, "mode": mode, "armed": o.armed, "landed": o.on_ground,
                             "phase": result.phase.value, "mission_seq": o.mission_seq},
        )  # fmt: skip
        self.publish(
            "tracks", now_s, {"live": result.live_tracks, "driving": result.driving_track,
                              "threats": {str(k): v[0] for k, v in threats.items()}},
        )  # fmt: skip
