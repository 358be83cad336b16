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
from typing import IO, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.islands.configurations import WARNING
from uamcas_mav.mavlink.link import Link
from uamcas_mav.mavlink.statustext import statustext_chunks
from uamcas_mav.mqtt.publisher import MqttPublisher

M = mavlink
_log = logging.getLogger("uamcas.daemon")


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
