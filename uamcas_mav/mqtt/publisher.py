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
import ssl
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlparse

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


@dataclass(frozen=True)
class Broker:
    """Where the events go: ``mqtt://[USER[:PASSWORD]@]HOST[:PORT]`` (1883), ``mqtts://...`` (TLS, 8883)."""

    host: str
    port: int
    tls: bool = False
    username: str | None = None
    password: str | None = field(default=None, repr=False)


def parse_mqtt_url(url: str) -> Broker:
    u = urlparse(url)
    if u.scheme not in ("mqtt", "tcp", "mqtts") or not u.hostname:
        raise MqttUrlError(f"{url!r}: expected mqtt://[USER[:PASSWORD]@]HOST[:PORT] or mqtts://...")
    tls = u.scheme == "mqtts"
    try:
        port = u.port or (8883 if tls else 1883)
    except ValueError as exc:
        raise MqttUrlError(f"{url!r}: {exc}") from None
    return Broker(u.hostname, port, tls, unquote(u.username) if u.username else None,
                  unquote(u.password) if u.password else None)  # fmt: skip


def tls_context(ca_file: Path | None) -> ssl.SSLContext:
    """The broker's certificate checked against ``ca_file`` (or the system's CAs), its name too."""
    try:
        return ssl.create_default_context(cafile=str(ca_file) if ca_file else None)
    except (OSError, ssl.SSLError) as exc:
        raise MqttUrlError(f"--mqtt-ca {ca_file}: {exc}") from None


class MqttPublisher:
    def __init__(self, url: str, vehicle: str, outbox_path: Path | None, *, ca_file: Path | None = None,
                 password: str | None = None) -> None:  # fmt: skip
        self.broker = b = parse_mqtt_url(url)
        self.host, self.port = b.host, b.port
        self._password = password if password is not None else b.password
        self._tls = tls_context(ca_file) if b.tls else None
        self.last_error: str | None = None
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
                    self.host, self.port, identifier=f"uamcas-{self.vehicle}", will=will, keepalive=KEEPALIVE_S,
                    username=self.broker.username, password=self._password, tls_context=self._tls,
                ) as client:  # fmt: skip
                    self.connected = True
                    self.last_error = None
                    self.stats["connects"] += 1
                    _log.info("MQTT connected to %s:%d%s", self.host, self.port, " (TLS)" if self._tls else "")
                    requests: asyncio.Task[None] | None = None
                    try:  # from here on a stop says "offline": a clean disconnect sends no last will
                        online = self._payload("status", float("nan"), {"state": "online"}, None)
                        await client.publish(status, online, qos=1, retain=True, timeout=PUBACK_TIMEOUT_S)
                        await client.subscribe(replay_topic(self.vehicle, REPLAY_REQUEST), qos=1)
                        requests = asyncio.create_task(self._listen(client), name="mqtt-replay-requests")
                        await self._drain(client)
                    finally:
                        if requests is not None:
                            requests.cancel()
                        with contextlib.suppress(aiomqtt.MqttError, asyncio.TimeoutError):
                            if asyncio.current_task().cancelling():  # type: ignore[union-attr]
                                offline = self._payload("status", float("nan"), {"state": "offline"}, None)
                                await client.publish(status, offline, qos=1, retain=True, timeout=1.0)
            except (aiomqtt.MqttError, ssl.SSLError, OSError) as exc:
                if self.connected:
                    _log.warning("MQTT broker lost (%s); %d events kept", exc, len(self.outbox.pending))
                else:
                    self._refused(exc)
                self.stats["connect_failures" if not self.connected else "disconnects"] += 1
            self.connected = False
            await asyncio.sleep(RECONNECT_S)

    def _refused(self, exc: BaseException) -> None:
        """One clear line per distinct reason (not one a second): a wrong password, a certificate not
        trusted, nobody listening. The events wait in the outbox meanwhile."""
        text = str(exc)
        low = text.lower()
        if "not authori" in low or "bad user name or password" in low or "code:4]" in low or "code:5]" in low:
            why = f"refused the credentials of {self.broker.username or '(no user)'}: {text}"
        elif isinstance(exc, ssl.SSLError) or "certificate" in low or "ssl" in low:
            why = f"TLS failed, the broker's certificate is not trusted (--mqtt-ca): {text}"
        else:
            why = f"not reachable: {text}"
        if why != self.last_error:
            self.last_error = why
            _log.error("MQTT %s:%d %s; %d events kept until it can deliver", self.host, self.port, why,
                       len(self.outbox.pending))  # fmt: skip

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
            asked = req.get("to_seq")
            last = int(asked) if asked is not None else max(first - 1, self.outbox.next_seq - 1)
            if first < 1 or (asked is not None and last < first):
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
