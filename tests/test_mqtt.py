"""MQTT against a real mosquitto started by the test on a free port: every event arrives, in order;
the broker killed and restarted mid-flight loses nothing; the last will says "offline"; the
persisted outbox survives a daemon restart with its sequence numbers."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import time

import pytest
from paho.mqtt import publish

from tests.daemon_harness import (
    M,
    UdpProxy,
    commands,
    daemon_args,
    free_udp_port,
    log_has,
    process,
    sitl_args,
    wait_for,
)
from tests.mqtt_broker import Subscriber, broker
from uamcas_mav.mqtt.outbox import Outbox
from uamcas_mav.mqtt.publisher import MqttPublisher
from uamcas_mav.mqtt.subscriber import Dedupe
from uamcas_mav.mqtt.topics import MAX_REPLAY, QOS1_KINDS, SCHEMA_VERSION


def test_outbox_persists_and_keeps_its_sequence(tmp_path) -> None:
    path = tmp_path / "outbox.jsonl"
    box = Outbox(path)
    for i in range(5):
        box.add("t", lambda seq, i=i: json.dumps({"seq": seq, "i": i}).encode())
    box.delivered(1)
    box.delivered(2)
    box.close()
    again = Outbox(path)  # a restarted daemon
    assert [e.seq for e in again.pending] == [3, 4, 5]
    assert again.add("t", lambda seq: b"x").seq == 6
    for seq in (3, 4, 5, 6):
        again.delivered(seq)
    again.close()
    third = Outbox(path)
    assert not third.pending and third.next_seq == 7  # delivered everything, the sequence goes on
    with path.open("a") as fh:
        fh.write('{"seq": 7, "topic": "t", "pay')  # a torn line after a crash
    fourth = Outbox(path)
    assert fourth.stats["journal_bad_line"] == 1 and not fourth.pending


def test_outbox_is_bounded_and_counts_what_it_drops(tmp_path) -> None:
    box = Outbox(tmp_path / "o.jsonl", max_pending=10)
    for _ in range(25):
        box.add("t", lambda seq: str(seq).encode())
    assert [e.seq for e in box.pending] == list(range(16, 26))
    assert box.stats["overflow_dropped"] == 15


def test_dedupe_drops_repeats_and_fills_gaps() -> None:
    d = Dedupe()
    ev = [json.dumps({"seq": s, "vehicle": "v"}).encode() for s in (1, 2, 2, 3, 6, 7, 4, 4, 5, 3, 8)]
    kept = [e["seq"] for e in (d.accept(p) for p in ev) if e is not None]
    assert kept == [1, 2, 3, 6, 7, 4, 5, 8] and d.duplicates == 3 and d.gaps == [(4, 5)]
    assert d.replay_request("v") is None and not d.missing["v"]  # filled
    d.accept(json.dumps({"seq": 12, "vehicle": "v"}).encode())
    assert json.loads(d.replay_request("v")) == {"from_seq": 9, "to_seq": 11}


def test_a_replay_request_is_bounded_and_a_bad_one_is_counted() -> None:
    pub = MqttPublisher("mqtt://127.0.0.1:1", "v", None)
    for _ in range(1500):
        pub.event("alert", 1.0, {"level": "INFO", "reason": "x", "track": None})
    for e in list(pub.outbox.pending):
        pub.outbox.delivered(e.seq)
    for bad in (b"not json", b"{}", b'{"from_seq": 0}', b'{"from_seq": 9, "to_seq": 3}', b"[1]"):
        pub.replay_request(bad)
    assert pub.stats["replay_bad_request"] == 5 and not pub._replays
    pub.replay_request(b'{"from_seq": 100}')  # to the newest, at most MAX_REPLAY
    events = [json.loads(p) for t, p, _ in pub._replays]
    assert [e["seq"] for e in events[:-1]] == list(range(100, 100 + MAX_REPLAY))
    assert events[-1] == {"from_seq": 100, "to_seq": 100 + MAX_REPLAY - 1, "not_kept": [],
                          "sent": list(range(100, 100 + MAX_REPLAY))}  # fmt: skip


def test_the_outbox_keeps_what_it_delivered_for_a_replay(tmp_path) -> None:
    path = tmp_path / "o.jsonl"
    box = Outbox(path, history=5)
    for _ in range(8):
        box.add("t", lambda seq: str(seq).encode())
    for seq in range(1, 8):
        box.delivered(seq)
    kept, gone = box.replay(1, 8)
    assert [e.seq for e in kept] == [3, 4, 5, 6, 7] and gone == [1, 2]  # 8 is pending: it goes out anyway
    box._compact_open()  # what the journal keeps across a restart
    box.close()
    again = Outbox(path, history=5)
    assert [e.seq for e in again.history] == [3, 4, 5, 6, 7] and [e.seq for e in again.pending] == [8]


@pytest.mark.slow(wall_s=33)
def test_flight_events_reach_a_subscriber_through_a_forgetful_broker(tmp_path) -> None:
    """Issue 11's sequence: a QoS-1 subscriber with a persistent session, the broker with mosquitto's
    defaults (persistence off) SIGKILLed mid-flight and restarted; the daemon reconnects and flushes
    its outbox into a broker that has forgotten the subscriber, which comes back only after that (it
    was cut off too) and sees a gap at the next event. It asks for the gap on replay/request; the
    daemon publishes those events again from its journal. Then seq 1..N are all there, each once."""
    with broker(tmp_path, persistence=False) as b:
        subs = [Subscriber(b.port, "uamcas/v1/#")]
        dport = free_udp_port()
        proxy = UdpProxy(dport)
        logs = tmp_path / "daemon"
        log = tmp_path / "daemon.log"

        def received() -> list[tuple[str, bytes, bool]]:
            return [m for s in subs for m in s.received]

        try:
            args = daemon_args(dport, "vectored_thrust", logs, "--depart-at", "0", "--mqtt", b.url)
            with process(args, log) as daemon:
                wait_for(lambda: log_has(log, "MQTT connected"), 30, "the daemon's MQTT link")
                with process(
                    sitl_args(proxy.port, "vectored_thrust", 40.0, "--until-landed"), tmp_path / "sitl.log"
                ) as sitl:
                    wait_for(lambda: commands(proxy, M.MAV_CMD_MISSION_START), 30, "the mission start")
                    time.sleep(3.0)  # about 120 s of flight at 40x, before the encounter
                    before = _acked(logs)
                    b.kill()  # SIGKILL mid-flight: no goodbye to anyone
                    subs[0].close()  # the operations centre is cut off too, for longer
                    time.sleep(3.0)
                    b.start()
                    # the daemon back on the broker and an event delivered there, to nobody: the new
                    # broker has no session for the subscriber, who is still away
                    wait_for(lambda: _acked(logs) > before, 60, "an event delivered while the subscriber is away")
                    subs.append(Subscriber(b.port, "uamcas/v1/#"))
                    sitl.wait(timeout=120)
                time.sleep(2.0)  # let the outbox drain
                dedupe = Dedupe()
                for t, p, _ in received():
                    if _sequenced(t):
                        dedupe.accept(p)
                request = dedupe.replay_request("sys1")
                assert request is not None, "no gap: nothing was lost on the way, so nothing is repaired here"
                gap = json.loads(request)
                publish.single("uamcas/v1/sys1/replay/request", request, qos=1, hostname="127.0.0.1", port=b.port)
                done = wait_for(lambda: [json.loads(p) for t, p, _ in received() if t.endswith("/replay/done")],
                                20, "the replay's end")[0]  # fmt: skip
                assert done["not_kept"] == [] and done["sent"] == list(range(gap["from_seq"], gap["to_seq"] + 1))
                os.kill(daemon.pid, signal.SIGKILL)  # a crash: the broker must publish the last will
                wait_for(
                    lambda: any(json.loads(p)["data"] == {"state": "offline"} for t, p, _ in received()
                                if t.endswith("/status")),
                    10, "the last will",
                )  # fmt: skip
        finally:
            proxy.close()
            for sub in subs:
                sub.close()
    journal = [json.loads(line) for line in (logs / "mqtt-outbox.jsonl").read_text().splitlines()]
    created = max(r.get("seq", r.get("ack", 0)) for r in journal)
    after = Dedupe()
    got = [e for e in (after.accept(p) for t, p, _ in received() if _sequenced(t)) if e]
    qos1 = [e for e in got if e["seq"] is not None]
    assert sorted(e["seq"] for e in qos1) == list(range(1, created + 1))  # every one, each once
    assert after.gaps and not after.missing["sys1"]  # there was a gap, and it is filled
    kinds = {e["kind"] for e in qos1}
    assert {"departure", "phase", "alert", "manoeuvre"} <= kinds <= QOS1_KINDS
    assert all(e["schema"] == SCHEMA_VERSION and e["vehicle"] == "sys1" for e in got)
    # Some of them were raised while the broker was down, and still arrived.
    during = [e for e in qos1 if e["kind"] == "manoeuvre" and e["data"]["action"].startswith("TurnTo")]
    assert during and during[0]["data"]["executed"]
    assert any(e["kind"] == "state" for e in got) and any(e["kind"] == "tracks" for e in got)
    log = (tmp_path / "daemon.log").read_text()
    assert "MQTT broker lost" in log and log.count("MQTT connected") >= 2


def _acked(logs) -> int:
    """The newest seq the broker acknowledged, from the daemon's journal."""
    journal = logs / "mqtt-outbox.jsonl"
    acks = []
    for line in journal.read_text().splitlines() if journal.exists() else []:
        with contextlib.suppress(ValueError):  # the line being written
            acks.append(json.loads(line).get("ack", 0))
    return max(acks, default=0)


def _sequenced(topic: str) -> bool:
    """The vehicle's events (not its status, not the replay protocol's own messages)."""
    return not topic.endswith("/status") and "/replay/" not in topic


def test_online_then_offline_on_a_clean_stop(tmp_path) -> None:
    with broker(tmp_path) as b:
        sub = Subscriber(b.port, "uamcas/v1/+/status")
        try:
            args = daemon_args(free_udp_port(), "multicopter", tmp_path / "d", "--mqtt", b.url)
            with process(args, tmp_path / "daemon.log") as daemon:
                wait_for(lambda: sub.received, 20, "the online status")
                os.kill(daemon.pid, signal.SIGTERM)
                stopped = time.monotonic()
                daemon.wait(10)
            wait_for(lambda: len(sub.received) >= 2, 5, "the offline status")
            took = time.monotonic() - stopped
        finally:
            sub.close()
    states = [json.loads(p)["data"]["state"] for _, p, _ in sub.received]
    assert states[:2] == ["online", "offline"]
    assert took < 1.5  # said by the daemon itself, not the last will (which takes 3 s)


def test_offline_even_when_stopped_while_saying_online(tmp_path) -> None:
    """Stopped while its "online" is still in flight (a SIGTERM within milliseconds of connecting), the
    publisher says "offline" all the same: a clean disconnect sends no last will, so the retained
    "online" would outlive the daemon."""
    with broker(tmp_path) as b:

        async def stop_at_once() -> None:
            pub = MqttPublisher(b.url, "sys9", None)
            task = asyncio.create_task(pub.run())
            while not pub.connected:  # connected: its "online" is being published
                await asyncio.sleep(0)
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task

        asyncio.run(stop_at_once())
        sub = Subscriber(b.port, "uamcas/v1/sys9/status")  # what an operations centre sees afterwards
        try:
            wait_for(lambda: sub.received, 5, "the retained status")
        finally:
            sub.close()
    assert [json.loads(p)["data"]["state"] for _, p, _ in sub.received] == ["offline"]
