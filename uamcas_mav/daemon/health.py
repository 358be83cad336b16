"""Whether the CAS can judge, and what the daemon has counted: own state degraded (no GLOBAL_POSITION_INT
for OWN_STATE_TIMEOUT_S: the CAS says so, never "no threat"), which streams are live, the vehicle's speed
limits against the configuration (said once, when every parameter has been answered or given up), and
the counters and status behind stats.json and ``--status-file``."""

from __future__ import annotations

import dataclasses
import logging
import time
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.daemon import limits
from uamcas_mav.daemon.output import Output
from uamcas_mav.daemon.params import ParamReader
from uamcas_mav.daemon.stacks import StackHandler
from uamcas_mav.daemon.streams import OWN_STATE, StreamManager
from uamcas_mav.islands.configurations import Configuration
from uamcas_mav.mavlink.udp import UdpLink

M = mavlink
OWN_STATE_TIMEOUT_S = 3.0  # no GLOBAL_POSITION_INT for this long: the CAS is degraded, and says so
_log = logging.getLogger("uamcas.daemon")


class Health:
    def __init__(self, out: Output, streams: StreamManager, params: ParamReader, config: Configuration) -> None:
        self.out, self.streams, self.params, self.config = out, streams, params, config
        self.degraded = False
        self._streams_live: dict[str, bool] = {}
        self._limits_checked = False

    def own_state(self, now_s: float, t_s: float, phase: str, link_up: bool) -> None:
        """``now_s`` on the pacing's clock, ``t_s`` on the autopilot's (the events'), ``phase`` the engine's."""
        age = self.streams.age_s(OWN_STATE, now_s)
        if age is None and self.streams.started_s is not None:
            age = now_s - self.streams.started_s  # asked for, never came
        degraded = link_up and age is not None and age > OWN_STATE_TIMEOUT_S
        if degraded != self.degraded:
            self.degraded = degraded
            text = "degraded: no own state for 3 s" if degraded else "own state restored"
            self.out.event(t_s, phase, text, None, "GLOBAL_POSITION_INT")
            self.out.statustext(M.MAV_SEVERITY_ERROR if degraded else M.MAV_SEVERITY_NOTICE, f"UAM-CAS {text}")
            if degraded:
                self.out.publish("alert", t_s, {"level": "DEGRADED", "reason": text, "track": None})
        live = self.streams.live(now_s)
        if live != self._streams_live:
            self._streams_live = live
            _log.info("streams live: %s", ", ".join(k for k, v in live.items() if v) or "none")
            self.out.publish("streams", t_s, {"live": live, "own_state": "degraded" if degraded else "ok"})

    def vehicle_limits(self, handler: StackHandler | None, t_s: float, phase: str) -> None:
        if self._limits_checked or handler is None or not self.params.done:
            return
        self._limits_checked = True
        findings = limits.check(handler.limits, self.params.values, self.config)
        for f in findings:
            self.out.event(t_s, phase, "vehicle limit", None, f.describe(), short=f.short)
            sign = "<" if f.short else ">"
            what = f.quantity.removesuffix("_m_s")
            self.out.statustext(M.MAV_SEVERITY_WARNING,
                                f"UAM-CAS: {what} {f.stack_value:.1f}{sign}{f.assumed:.1f} m/s {f.param}")  # fmt: skip
        self.out.publish("limits", t_s, {"findings": [dataclasses.asdict(f) for f in findings]})


def counters(d: Any) -> dict[str, Any]:
    """Everything the daemon ``d`` counted: what it did, and every input it dropped and why (stats.json)."""
    link, mqtt, tlog = d.link, d.mqtt, d.tlog
    return {
        "daemon": {**d.stats, **d.impostors.stats},
        "track_inputs": dict(d.engine.tracks.drops),
        "adsb": dict(d.tracks.stats),
        "own_state_rejected": d.own.rejected,
        "codec": dict(d.codec.errors),
        "signing": _signing_counts(d.codec, d.traffic_codec),
        "link": dict(link.stats) if link is not None else {},
        "peer": _peer_counts(link, d.traffic_link),
        "traffic_link": dict(d.traffic_link.stats) if d.traffic_link is not None else {},
        "streams": d.streams.report(d.pacing.clock()),
        "stream_requests": dict(d.streams.stats),
        "params": {"values": d.params.values, "absent": sorted(d.params.absent)},
        "flight_phase": d.flight.phase.value,
        "flights": d.flight.flights,
        "commands": dict(d.confirm.stats),
        "mission": dict(d.missions.stats),
        "mqtt": {**mqtt.stats, **mqtt.outbox.stats} if mqtt else {},
        "tracks_live": d.engine.tracks.size,
        "outbox_pending": len(mqtt.outbox.pending) if mqtt else 0,
        "outbox_history": len(mqtt.outbox.history) if mqtt else 0,
        "link_losses": d.session.watch.losses,
        "tlog": {"frames": tlog.frames, **tlog.stats} if tlog is not None else {},
        "cpu_s": round(time.process_time() - d.cpu0, 3) if d.cpu0 is not None else None,
        "gc": d.gc.report(),
    }


def status(d: Any) -> dict[str, Any]:
    """For ``--status-file`` (a health check): is it connected, to what, doing what, and what it has
    counted so far (a soak samples it)."""
    handler = d.handler
    return {"master": str(d.master), "link_up": handler is not None and d.session.watch.up,
            "autopilot": handler.name if handler is not None else None,
            "flight": d.flight.phase.value, "phase": d.engine.phase.value,
            "mqtt": None if d.mqtt is None else d.mqtt.connected,
            "counters": counters(d)}  # fmt: skip


def _peer_counts(*links: Any) -> dict[str, Any]:
    """udpin links: who is the peer, and what was refused before it was earned, by reason and address."""
    out = {}
    for name, link in zip(("master", "traffic"), links, strict=True):
        if isinstance(link, UdpLink) and link.endpoint.kind == "udpin":
            g = link.gate
            first = list(g.by_address.items())[:16]
            out[name] = {"peer": None if link.peer is None else f"{link.peer[0]}:{link.peer[1]}",
                         "refused": dict(g.counts), "addresses": g.addresses_seen,
                         "by_address": {f"{a[0]}:{a[1]}": dict(c) for a, c in first}}  # fmt: skip
    return out


def _signing_counts(master: Any, traffic: Any) -> dict[str, Any]:
    """Frames taken and dropped by the signature check, per link (empty without a key)."""
    codecs = {"master": master, "traffic": traffic}
    return {k: dict(c.verifier.counts) for k, c in codecs.items() if c is not None and c.verifier is not None}
