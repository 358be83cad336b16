"""The topic tree and the JSON envelope (docs/mqtt.md), schema version 1.

``uamcas/v1/<vehicle>/<kind>``, one vehicle per daemon (``--vehicle-id``, default ``sys<N>``):

=============  ====  ======  ================================================================
kind           QoS   retain  payload ``data``
=============  ====  ======  ================================================================
status         1     yes     ``{"state": "online" | "offline"}`` (offline is the last will)
alert          1     no      ``{"level", "reason", "track"}``
manoeuvre      1     no      ``{"action", "executed", "detail", "track", "requested_t_s"}``
phase          1     no      ``{"from", "to", "reason", "track"}``
departure      1     no      ``{"decision", "route", "ground_delay_s", "reason"}``
link           1     no      ``{"event": "lost" | "restored" | "reboot", "outage_s"}``
authority      1     no      ``{"commanding", "reason"}``
flight         1     no      per-flight metrics at touch-down
flight_phase   1     no      ``{"from", "to", "reason"}`` (waiting, departure, watching, airborne, landed)
streams        1     no      ``{"live": {message: bool}, "own_state": "ok" | "degraded"}`` on a change
limits         1     no      ``{"findings": [{"quantity", "param", "stack_value", "assumed", "short"}]}``
state          0     no      own state, 1 Hz (latest wins: not kept while the broker is away)
tracks         0     no      track summary, 1 Hz (latest wins)
=============  ====  ======  ================================================================

Every payload: ``{"schema": 1, "seq": N, "vehicle", "kind", "t_s" (autopilot time),
"time_unix", "data"}``. ``seq`` rises by one per QoS-1 event across daemon restarts (it is in
the persisted outbox), so a subscriber detects loss as a gap and drops duplicates by ``seq``.
"""

from __future__ import annotations

SCHEMA_VERSION = 1
ROOT = "uamcas/v1"
QOS1_KINDS = frozenset({"status", "alert", "manoeuvre", "phase", "departure", "link", "authority", "flight",
                        "flight_phase", "streams", "limits"})
QOS0_KINDS = frozenset({"state", "tracks"})
KINDS = QOS1_KINDS | QOS0_KINDS


REPLAY_REQUEST = "replay/request"  # a subscriber asks: {"from_seq": N, "to_seq": M} (at most MAX_REPLAY events)
REPLAY_DONE = "replay/done"  # the daemon answers, after the events themselves on their own topics
MAX_REPLAY = 1000


def replay_topic(vehicle: str, which: str) -> str:
    return f"{ROOT}/{vehicle}/{which}"


def topic(vehicle: str, kind: str) -> str:
    if kind not in KINDS:
        raise ValueError(f"unknown MQTT event kind {kind!r} (one of {sorted(KINDS)})")
    return f"{ROOT}/{vehicle}/{kind}"
