"""Publish the daemon's events through aiomqtt, in order, with nothing lost while the broker is away.

QoS-1 events go through the persisted outbox (``outbox.py``) and leave it only on PUBACK, oldest
first, one at a time — so order holds across broker restarts and daemon restarts alike, and a
re-send after a lost PUBACK is the only duplicate (QoS 1's "at least once"; subscribers drop it
by ``seq``). QoS-0 kinds (state, tracks) keep only their latest value and go out when connected.
``status`` is retained: "online" on connect, "offline" as the last will and on a clean stop.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from collections import Counter, deque
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import aiomqtt

from uamcas_mav.errors import UamcasError
from uamcas_mav.mqtt.outbox import Outbox
from uamcas_mav.mqtt.topics import (
    MAX_REPLAY,
    QOS0_KINDS,
    REPLAY_DONE,
    REPLAY_REQUEST,
    SCHEMA_VERSION,
    replay_topic,
    topic,
)

_log = logging.getLogger("uamcas.mqtt")
RECONNECT_S = 1.0
PUBACK_TIMEOUT_S = 5.0
KEEPALIVE_S = 2  # the broker publishes the last will after 1.5 x this without a packet


class MqttUrlError(UamcasError, ValueError):
    pass


def parse_mqtt_url(url: str) -> tuple[str, int]:
    u = urlparse(url)
    if u.scheme not in ("mqtt", "tcp") or not u.hostname:
        raise MqttUrlError(f"{url!r}: expected mqtt://HOST[:PORT]")
    return u.hostname, u.port or 1883


class MqttPublisher:
    def __init__(self, url: str, vehicle: str, outbox_path: Path | None) -> None:
        self.host, self.port = parse_mqtt_url(url)
        self.vehicle = vehicle
        self.outbox = Outbox(outbox_path)
        self._latest: dict[str, bytes] = {}
        self._replays: deque[tuple[str, bytes, bool]] = deque()  # (topic, payload, retain) asked for again
        self._wake = asyncio.Event()
        self.connected = False
        self.stats: Counter[str] = Counter()

    def _payload(self, kind: str, t_s: float, data: dict[str, Any], seq: int | None) -> bytes:
        body = {
            "schema": SCHEMA_VERSION,
            "seq": seq,
            "vehicle": self.vehicle,
            "kind": kind,
            "t_s": round(t_s, 3) if t_s == t_s else None,
            "time_unix": round(time.time(), 3),
            "data": data,
        }
        return json.dumps(body, allow_nan=False, default=str).encode()

    def event(self, kind: str, t_s: float, data: dict[str, Any]) -> None:
        """Queue one event (never blocks, never raises for a broker that is down)."""
        t = topic(self.vehicle, kind)
        if kind in QOS0_KINDS:
            self._latest[t] = self._payload(kind, t_s, data, None)
            if not self.connected:
                self.stats["qos0_while_offline"] += 1
        else:
            self.outbox.add(t, lambda seq: self._payload(kind, t_s, data, seq), retain=kind == "status")
        self._wake.set()

    async def run(self) -> None:
        status = topic(self.vehicle, "status")
        will = aiomqtt.Will(status, self._payload("status", float("nan"), {"state": "offline"}, None), 1, True)
        while True:
            try:
                async with aiomqtt.Client(
                    self.host, self.port, identifier=f"uamcas-{self.vehicle}", will=will, keepalive=KEEPALIVE_S
                ) as client:
                    self.connected = True
                    self.stats["connects"] += 1
                    _log.info("MQTT connected to %s:%d", self.host, self.port)
                    online = self._payload("status", float("nan"), {"state": "online"}, None)
                    await client.publish(status, online, qos=1, retain=True, timeout=PUBACK_TIMEOUT_S)
                    await client.subscribe(replay_topic(self.vehicle, REPLAY_REQUEST), qos=1)
                    requests = asyncio.create_task(self._listen(client), name="mqtt-replay-requests")
                    try:
                        await self._drain(client)
                    finally:
                        requests.cancel()
                        with contextlib.suppress(aiomqtt.MqttError, asyncio.TimeoutError):
                            if asyncio.current_task().cancelling():  # type: ignore[union-attr]
                                offline = self._payload("status", float("nan"), {"state": "offline"}, None)
                                await client.publish(status, offline, qos=1, retain=True, timeout=1.0)
            except aiomqtt.MqttError as exc:
                if self.connected:
                    _log.warning("MQTT broker lost (%s); %d events kept", exc, len(self.outbox.pending))
                self.stats["connect_failures" if not self.connected else "disconnects"] += 1
            self.connected = False
            await asyncio.sleep(RECONNECT_S)

    async def _listen(self, client: aiomqtt.Client) -> None:
        async for m in client.messages:
            self.replay_request(bytes(m.payload))  # type: ignore[arg-type]

    def replay_request(self, payload: bytes) -> None:
        """A subscriber that saw a gap asks for ``{"from_seq": N, "to_seq": M}`` (M optional: up to the
        newest; at most MAX_REPLAY events). The events still kept go out again on their own topics,
        then ``replay/done`` says which were sent and which are no longer kept. A bad request is
        counted and logged, never raised."""
        try:
            req = json.loads(payload)
            first = int(req["from_seq"])
            last = int(req.get("to_seq") or self.outbox.next_seq - 1)
            if first < 1 or last < first:
                raise ValueError(f"from_seq {first}, to_seq {last}")
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            self.stats["replay_bad_request"] += 1
            _log.warning("MQTT replay request %r refused: %s", payload[:200], exc)
            return
        last = min(last, first + MAX_REPLAY - 1)
        kept, gone = self.outbox.replay(first, last)
        self._replays.extend((e.topic, e.payload, False) for e in kept)
        done = {"from_seq": first, "to_seq": last, "sent": [e.seq for e in kept], "not_kept": gone}
        self._replays.append((replay_topic(self.vehicle, REPLAY_DONE), json.dumps(done).encode(), False))
        self.stats["replay_requests"] += 1
        self.stats["replayed_events"] += len(kept)
        self._wake.set()

    async def _drain(self, client: aiomqtt.Client) -> None:
        while True:
            e = self.outbox.peek()
            if e is not None:
                await client.publish(e.topic, e.payload, qos=1, retain=e.retain, timeout=PUBACK_TIMEOUT_S)
                self.outbox.delivered(e.seq)
                self.stats["published"] += 1
                continue
            if self._replays:
                t, payload, retain = self._replays[0]
                await client.publish(t, payload, qos=1, retain=retain, timeout=PUBACK_TIMEOUT_S)
                self._replays.popleft()
                continue
            if self._latest:
                t, payload = self._latest.popitem()
                await client.publish(t, payload, qos=0)
                self.stats["published_qos0"] += 1
                continue
            self._wake.clear()
            await self._wake.wait()

    def close(self) -> None:
        self.outbox.close()
