"""MQTT against a real mosquitto started by the test on a free port: every event arrives, in order;
the broker killed and restarted mid-flight loses nothing; the last will says "offline"; the
persisted outbox survives a daemon restart with its sequence numbers."""

from __future__ import annotations

import json
import os
import signal
import time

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
from uamcas_mav.mqtt.subscriber import Dedupe
from uamcas_mav.mqtt.topics import QOS1_KINDS, SCHEMA_VERSION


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


def test_dedupe_drops_repeats_and_reports_gaps() -> None:
    d = Dedupe()
    ev = [json.dumps({"seq": s, "vehicle": "v"}).encode() for s in (1, 2, 2, 3, 5, 4, 6)]
    kept = [e["seq"] for e in (d.accept(p) for p in ev) if e is not None]
    assert kept == [1, 2, 3, 5, 6] and d.duplicates == 2 and d.gaps == [(4, 4)]


def test_flight_events_survive_a_broker_restart(tmp_path) -> None:
    with broker(tmp_path) as b:
        sub = Subscriber(b.port, "uamcas/v1/#")
        dport = free_udp_port()
        proxy = UdpProxy(dport)
        logs = tmp_path / "daemon"
        outage = {}
        try:
            args = daemon_args(dport, "vectored_thrust", logs, "--depart-at", "0", "--mqtt", b.url)
            with process(args, tmp_path / "daemon.log") as daemon:
                wait_for(lambda: log_has(tmp_path / "daemon.log", "MQTT connected"), 30, "the daemon's MQTT link")
                with process(
                    sitl_args(proxy.port, "vectored_thrust", 40.0, "--until-landed"), tmp_path / "sitl.log"
                ) as sitl:
                    wait_for(lambda: commands(proxy, M.MAV_CMD_MISSION_START), 30, "the mission start")
                    time.sleep(5.5)  # about 220 s of flight at 40x: the encounter is next
                    time.sleep(1.5)  # (and the broker has saved the subscriber's session)
                    b.kill()  # SIGKILL mid-flight: no goodbye to anyone
                    outage["from"] = time.monotonic()
                    time.sleep(3.0)  # the avoidance happens while the broker is away
                    b.start()
                    outage["to"] = time.monotonic()
                    sitl.wait(timeout=120)
                time.sleep(2.0)  # let the outbox drain
                os.kill(daemon.pid, signal.SIGKILL)  # a crash: the broker must publish the last will
                wait_for(
                    lambda: any(json.loads(p)["data"] == {"state": "offline"} for t, p, _ in sub.received
                                if t.endswith("/status")),
                    10, "the last will",
                )  # fmt: skip
        finally:
            proxy.close()
            sub.close()
    journal = [json.loads(line) for line in (logs / "mqtt-outbox.jsonl").read_text().splitlines()]
    created = max(r.get("seq", r.get("ack", 0)) for r in journal)
    dedupe = Dedupe()
    got = [e for e in (dedupe.accept(p) for t, p, _ in sub.received if not t.endswith("/status")) if e]
    qos1 = [e for e in got if e["seq"] is not None]
    assert [e["seq"] for e in qos1] == list(range(1, created + 1)), dedupe.gaps  # all of them, in order
    assert dedupe.gaps == []
    kinds = {e["kind"] for e in qos1}
    assert {"departure", "phase", "alert", "manoeuvre"} <= kinds <= QOS1_KINDS
    assert all(e["schema"] == SCHEMA_VERSION and e["vehicle"] == "sys1" for e in got)
    # Some of them were raised while the broker was down, and still arrived.
    during = [e for e in qos1 if e["kind"] == "manoeuvre" and e["data"]["action"].startswith("TurnTo")]
    assert during and during[0]["data"]["executed"]
    assert any(e["kind"] == "state" for e in got) and any(e["kind"] == "tracks" for e in got)
    log = (tmp_path / "daemon.log").read_text()
    assert "MQTT broker lost" in log and log.count("MQTT connected") >= 2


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
