"""The daemon free-running against the SITL in accelerated real time (no lockstep: as against a real
ArduPilot), through a proxy the test controls: link cut and restored, hostile frames, a GUIDED
mode the autopilot refuses, a pilot taking over, a daemon restart mid-flight; and the .tlog."""

from __future__ import annotations

import datetime
import itertools
import json
import os
import random
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from tests.daemon_harness import (
    LinkFaults,
    M,
    UdpProxy,
    commands,
    daemon_args,
    events,
    free_udp_port,
    log_has,
    process,
    sitl_args,
    stats,
    statustexts,
    wait_for,
)
from tests.mqtt_broker import Subscriber, broker
from uamcas_mav.islands import load_islands
from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.route_mission import route_mission, stack_mission
from uamcas_mav.mqtt.subscriber import Dedupe

SPEEDUP = 20.0  # 40x flaked once beside the real-stack flights (a resume after a restart flown late)
CONFIG = "vectored_thrust"  # scenario 5: TurnTo right at about 372 s sim, ResumeRoute at 431 s, lands at 820 s
#: the flights end here, past the encounter's resume (the landing at V2 is asserted elsewhere): CI time
PAST_RESUME = ("--duration", "520")


def executed(log_dir) -> list[str]:
    return [e["action"] for e in events(log_dir) if e.get("status") == "executed" and e["phase"] != "ground"]


def fly(tmp_path, *, sitl_extra=PAST_RESUME, daemon_extra=("--depart-at", "0"), during=None, before=None):
    """One free-running flight; ``before(proxy)`` runs before the SITL starts, ``during(proxy, sitl, logs)``
    while it flies."""
    dport = free_udp_port()
    proxy = UdpProxy(dport)
    logs = tmp_path / "daemon"
    try:
        with process(daemon_args(dport, CONFIG, logs, *daemon_extra), tmp_path / "daemon.log") as daemon:
            wait_for(lambda: log_has(tmp_path / "daemon.log", "listening on"), 30, "the daemon's socket")
            if before is not None:
                before(proxy)
            with process(sitl_args(proxy.port, CONFIG, SPEEDUP, *sitl_extra), tmp_path / "sitl.log") as sitl:
                if during is not None:
                    during(proxy, sitl, logs)
                sitl.wait(timeout=120)
            assert daemon.poll() is None, "the daemon died"
    finally:
        proxy.close()
    assert stats(logs)["link"].get("handler_errors", 0) == 0  # no message made the daemon raise
    return proxy, logs


@pytest.mark.slow(wall_s=30)
def test_link_cut_restored_and_tlog(tmp_path) -> None:
    def cut(proxy, sitl, logs):
        wait_for(lambda: proxy.sent("MISSION_ITEM_INT"), 30, "the mission upload")
        wait_for(lambda: commands(proxy, M.MAV_CMD_MISSION_START), 30, "the mission start")
        proxy.cut = True
        wait_for(lambda: log_has(tmp_path / "daemon.log", "link lost"), 10, "link loss detection")
        proxy.cut = False
        wait_for(lambda: log_has(tmp_path / "daemon.log", "link restored"), 10, "link recovery")

    proxy, logs = fly(tmp_path, during=cut)
    ev = [e["action"] for e in events(logs)]
    assert "link lost" in ev and "link restored" in ev
    assert ev.index("link lost") < ev.index("link restored")
    done = executed(logs)
    assert done[0].startswith("TurnTo") and done[-1] == "ResumeRoute", done
    assert stats(logs)["link_losses"] == 1
    # The daemon's own heartbeat: component 196, an onboard controller, about 1 Hz of wall time.
    hb = proxy.sent("HEARTBEAT")
    assert hb and all(m.get_srcComponent() == 196 and m.type == M.MAV_TYPE_ONBOARD_CONTROLLER for m in hb)
    # The .tlog opens with pymavlink's reader (what MAVProxy and MAVExplorer use) and holds both sides.
    log = mavutil.mavlink_connection(str(logs / "session.tlog"))
    seen: dict[tuple[int, str], int] = {}
    stamps = []
    while (m := log.recv_match()) is not None:
        key = (m.get_srcComponent(), m.get_type())
        seen[key] = seen.get(key, 0) + 1
        stamps.append(m._timestamp)
    assert seen[(1, "GLOBAL_POSITION_INT")] > 100 and seen[(1, "HEARTBEAT")] > 5
    assert seen[(196, "HEARTBEAT")] > 3 and seen[(196, "COLLISION")] >= 1 and seen[(196, "COMMAND_LONG")] >= 3
    assert seen[(156, "ADSB_VEHICLE")] > 10
    assert stamps == sorted(stamps) and abs(stamps[-1] - os.path.getmtime(logs / "session.tlog")) < 60
    # And MAVProxy's log tool (mavlogdump.py, installed with pymavlink) reads it as a user would.
    dump = subprocess.run(
        [sys.executable, str(Path(sys.executable).parent / "mavlogdump.py"), "--types", "COLLISION,STATUSTEXT",
         str(logs / "session.tlog")], capture_output=True, text=True, timeout=60, check=True,
    )  # fmt: skip
    assert "COLLISION {" in dump.stdout and "UAM-CAS" in dump.stdout


def hostile(proxy: UdpProxy, flood: int = 10_000, seed: int = 7) -> dict[str, int]:
    """Random bytes, broken CRCs, truncated frames, off-globe positions, 10,000 tracks, a flapping id."""
    rng = random.Random(seed)
    sensor = Codec(1, 156)
    mav = sensor.mav
    sent = {"random": 0, "bad_crc": 0, "truncated": 0, "off_globe": 0, "flood": 0, "flap": 0}
    for _ in range(200):
        proxy.inject(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
        sent["random"] += 1

    def adsb(icao: int, lat: float, lon: float, callsign: bytes = b"DRN00001") -> bytes:
        return sensor.encode(
            mav.adsb_vehicle_encode(
                icao, round(lat * 1e7), round(lon * 1e7), M.ADSB_ALTITUDE_TYPE_GEOMETRIC, 750_000, 9000, 1500, 0,
                callsign, M.ADSB_EMITTER_TYPE_UAV, 0,
                M.ADSB_FLAGS_VALID_COORDS | M.ADSB_FLAGS_VALID_ALTITUDE | M.ADSB_FLAGS_VALID_HEADING
                | M.ADSB_FLAGS_VALID_VELOCITY, 0,
            )
        )  # fmt: skip

    for i in range(100):
        frame = bytearray(adsb(900_000 + i, 48.0, 11.0))
        frame[-1] ^= 0xFF  # CRC broken
        proxy.inject(bytes(frame))
        proxy.inject(bytes(frame[: len(frame) // 2]))
        sent["bad_crc"] += 1
        sent["truncated"] += 1
    for i in range(50):  # a valid frame with a latitude of 200 deg
        proxy.inject(sensor.encode(mav.adsb_vehicle_encode(
            910_000 + i, 2_000_000_000, 0, 0, 0, 0, 0, 0, b"DRN", 14, 0, M.ADSB_FLAGS_VALID_COORDS, 0)))  # fmt: skip
        sent["off_globe"] += 1
    for i in range(flood):  # unique ids, far to the north-east of the route: live tracks, no threat
        proxy.inject(adsb(1_000_000 + i, 48.6 + (i % 100) * 0.001, 12.0 + (i // 100) * 0.001))
        sent["flood"] += 1
        if i % 500 == 499:
            time.sleep(0.02)  # 10,000 tracks in about half a second
    for k in range(40):  # one id jumping 20 km back and forth, and between drone and bird
        proxy.inject(adsb(777_777, 48.6 if k % 2 else 48.8, 12.2, b"DRN77777" if k % 3 else b"BRD77777"))
        sent["flap"] += 1
        time.sleep(0.01)
    gimbal = Codec(1, 154)  # another component of the vehicle sending a position: not the own state
    for k in range(20):
        proxy.inject(gimbal.encode(gimbal.mav.global_position_int_encode(k, 480000000, 110000000, 0, 0, 0, 0, 0, 0)))
        sent["other_component"] = sent.get("other_component", 0) + 1
    return sent


def impostor(daemon_port: int, n: int = 20, position: bool = True) -> None:
    """Another address claiming to be the autopilot (1:1, ArduPilot), with a position of its own."""
    fake = Codec(1, 1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for k in range(n):
            s.sendto(fake.encode(fake.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                           M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 4)),
                     ("127.0.0.1", daemon_port))  # fmt: skip
            if position:
                s.sendto(fake.encode(fake.mav.global_position_int_encode(k, 480000000, 110000000, 0, 0, 0, 0, 0, 0)),
                         ("127.0.0.1", daemon_port))  # fmt: skip
            time.sleep(0.02)


@pytest.mark.slow(wall_s=30)
def test_hostile_frames_counted_and_avoidance_still_flown(tmp_path) -> None:
    sent: dict[str, int] = {}

    def attack(proxy, sitl, logs):
        wait_for(lambda: commands(proxy, M.MAV_CMD_MISSION_START), 30, "the mission start")
        sent.update(hostile(proxy))
        impostor(proxy.daemon_addr[1])
        time.sleep(1.2)  # the next second's 20 looks at other addresses' datagrams
        for _ in range(12):  # a spoofer changing its source port: a few alerts a minute, the rest counted
            impostor(proxy.daemon_addr[1], 1, position=False)

    early: dict[str, int] = {}

    def before(proxy):  # the same, from the address the autopilot will speak from, before it does
        early.update(hostile(proxy, flood=1_000, seed=8))

    _, logs = fly(tmp_path, during=attack, before=before)
    s = stats(logs)
    # Before the autopilot: all refused (no ADS-B, no own state, nothing handled), counted by reason
    refused = s["peer"]["master"]["refused"]
    assert refused["not_mavlink"] == early["random"] + early["bad_crc"] + early["truncated"], refused
    mavlink = early["off_globe"] + early["flood"] + early["flap"] + early["other_component"]
    assert refused["not_autopilot"] >= mavlink and set(refused) == {"not_mavlink", "not_autopilot"}, refused
    assert s["link"]["peer_refused"] == sum(refused.values()) and s["link"]["peer_earned"] == 1
    # Another address claiming the autopilot's ids: one alert, no takeover; a gimbal's position ignored.
    impostors = [e for e in events(logs) if e["action"] == "impostor"]
    assert len(impostors) == 3 and "another HEARTBEAT as the autopilot 1:1 from 127.0.0.1:" in impostors[0]["detail"]
    assert s["daemon"]["impostor_alerts_held"] == 10, s["daemon"]  # 13 addresses, 3 alerts a minute
    assert s["daemon"]["impostor_heartbeats"] >= 1 and s["link"]["foreign_peer"] >= 40, (s["daemon"], s["link"])
    assert s["daemon"]["own_state_other_component"] == sent.pop("other_component")
    done = executed(logs)
    assert done[0].startswith("TurnTo") and done[-1] == "ResumeRoute", done
    assert s["codec"].get("bad_data", 0) + s["codec"].get("truncated", 0) + s["codec"].get("malformed", 0) >= 200
    assert s["adsb"]["out_of_range"] == sent["off_globe"]
    drops = s["track_inputs"]
    # Every datagram is accounted for: handled by the daemon, or counted as dropped by the kernel.
    assert s["link"]["rx_datagrams"] + s["link"]["kernel_drops"] >= sum(sent.values()), (s["link"], sent)
    assert s["link"]["peer_refused"] + s["link"]["kernel_drops"] >= sum(early.values())
    assert s["link"]["kernel_drops"] == 0, s["link"]
    # The flood's tracks were live, then aged out — or, at 40x, arrived more than the 3 s track
    # age (75 ms of wall time) before the step that read them, and were dropped as stale: counted.
    assert drops["expired"] + drops["stale"] >= 10_000, drops
    assert s["link"].get("handler_errors", 0) == 0
    assert s["link_losses"] == 0  # 10,000 datagrams in a burst did not starve the heartbeats


@pytest.mark.slow(wall_s=30)
def test_guided_refused_is_retried_then_escalated(tmp_path) -> None:
    proxy, logs = fly(tmp_path, sitl_extra=("--deny-mode", "GUIDED", *PAST_RESUME))
    ev = events(logs)
    failed = [e for e in ev if e.get("status") == "failed"]
    assert failed and failed[0]["action"].startswith("TurnTo")
    assert "DENIED after 3 attempts" in failed[0]["detail"]
    assert not [e for e in ev if e.get("status") == "executed" and e["action"].startswith("TurnTo")]
    modes = [m.confirmation for m in commands(proxy, M.MAV_CMD_DO_SET_MODE) if int(m.param2) == 15]
    assert modes[-3:] == [0, 1, 2], modes  # the failing manoeuvre's three attempts, numbered
    assert any(sev == M.MAV_SEVERITY_CRITICAL and "FAILED" in text for sev, text in statustexts(proxy))
    assert stats(logs)["commands"]["escalated"] >= 1


@pytest.mark.slow(wall_s=30)
def test_pilot_mode_change_stops_commanding(tmp_path) -> None:
    gcs = Codec(255, 190)

    def take_over(proxy, sitl, logs):
        wait_for(lambda: commands(proxy, M.MAV_CMD_DO_REPOSITION), 60, "the avoidance")
        time.sleep(0.5)
        # The pilot switches to LOITER (ArduPlane/QuadPlane 12 ... the SITL flies Plane modes for VTOLs: QLOITER 19)
        loiter = gcs.mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 19, 0, 0, 0, 0, 0)
        proxy.sitl_side.sendto(gcs.encode(loiter), proxy.sitl_addr)
        wait_for(lambda: log_has(tmp_path / "daemon.log", "UAM-CAS stops commanding"), 20, "the hand-over")

    # the hand-over is at about 400 s of sim time; the run goes on to 520 s, where a daemon still
    # commanding would have resumed the route
    proxy, logs = fly(tmp_path, during=take_over)
    ev = events(logs)
    hand = next(e for e in ev if e["action"] == "pilot has control")
    assert "QLOITER" in hand["detail"]
    after = [m for m in proxy.sent("COMMAND_LONG") + proxy.sent("COMMAND_INT")]
    assert after  # the daemon had commanded before
    later_cmds = [e for e in ev if e["t_s"] > hand["t_s"] and e.get("status") == "executed"]
    assert later_cmds == [], later_cmds


@pytest.mark.slow(wall_s=30)
def test_restart_mid_flight_reacquires_and_avoids(tmp_path) -> None:
    dport = free_udp_port()
    proxy = UdpProxy(dport)
    first, second = tmp_path / "first", tmp_path / "second"
    try:
        with process(sitl_args(proxy.port, CONFIG, SPEEDUP, *PAST_RESUME), tmp_path / "sitl.log") as sitl:
            with process(daemon_args(dport, CONFIG, first, "--depart-at", "0"), tmp_path / "first.log") as a:
                wait_for(lambda: commands(proxy, M.MAV_CMD_MISSION_START), 30, "the mission start")
                time.sleep(4.0)  # about 80 s into the flight
                os.kill(a.pid, 9)  # a crash, not a clean stop
                a.wait()
            with process(daemon_args(dport, CONFIG, second), tmp_path / "second.log") as b:
                sitl.wait(timeout=120)
                assert b.poll() is None
    finally:
        proxy.close()
    ev = events(second)
    actions = [e["action"] for e in ev]
    assert "re-acquired in flight" in actions and "mission read" in actions, actions
    read = next(e for e in ev if e["action"] == "mission read")
    uploaded = stack_mission(route_mission(load_islands().geography, "route1"), "ardupilot_vtol")
    assert read["detail"] == f"{len(uploaded)} items"  # the route the first daemon uploaded, home item 0 included
    assert stats(second)["link"].get("handler_errors", 0) == 0
    done = executed(second)
    assert done[0].startswith("TurnTo") and done[-1] == "ResumeRoute", done
    assert "DepartOnRoute" not in " ".join(actions)  # it did not try to start the flight again
    assert log_has(tmp_path / "sitl.log", "stopped at")


def test_the_daemon_says_what_it_waits_for_within_5_s(tmp_path) -> None:
    """Started with nothing on its port and no departure: it says both, not a silent wait."""
    log = tmp_path / "daemon.log"
    with process(daemon_args(free_udp_port(), "multicopter", tmp_path / "logs"), log):
        wait_for(lambda: log_has(log, "no autopilot HEARTBEAT on udpin:127.0.0.1"), 20.0, "the no-autopilot line")
    lines = log.read_text().splitlines()

    def at(text: str) -> datetime.datetime:
        line = next(x for x in lines if text in x)
        return datetime.datetime.strptime(line[:23], "%Y-%m-%d %H:%M:%S,%f")

    assert (at("no autopilot HEARTBEAT") - at("listening on")).total_seconds() < 5.0  # from its link being up
    assert log_has(log, "no departure set") and log_has(log, "pass --depart-at S")


def test_json_log_lines(tmp_path) -> None:
    """--log-format json: every line one JSON object with its time, level, logger and message."""
    log = tmp_path / "daemon.log"
    with process([*daemon_args(free_udp_port(), "multicopter", tmp_path / "logs"), "--log-format", "json"], log):
        wait_for(lambda: log_has(log, "no autopilot HEARTBEAT"), 10.0, "the no-autopilot line")
    lines = [json.loads(line) for line in log.read_text().splitlines()]
    assert {"t", "level", "logger", "msg"} <= set(lines[0])
    assert any(x["msg"].startswith("listening on") and x["level"] == "INFO" for x in lines)
    assert any("no autopilot HEARTBEAT" in x["msg"] and x["level"] == "WARNING" for x in lines)
    assert lines[-1]["msg"].startswith("stopped: ")  # SIGTERM: a clean stop with its counters


@pytest.mark.slow(wall_s=65)
def test_a_lossy_link_cut_ten_times_still_avoids_and_mqtt_loses_nothing(tmp_path) -> None:
    """Issue 11's bad radio, from the mission start on: 20 % of the datagrams lost, 5 % duplicated, 5 %
    reordered, each way, and the link cut 10 times for 1-5 s of the flight's time (at 10x: 0.1-0.5 s
    of wall time, under the daemon's 3 s link-loss time) between the caution entry and the resume.
    The avoidance still happens, or the daemon escalates it honestly (a command unanswered three
    times: failed, said at CRITICAL); on MQTT every event arrives once (a duplicated ACK made no
    second event)."""
    speedup = 10.0
    rng = random.Random(5)
    with broker(tmp_path) as b:
        sub = Subscriber(b.port, "uamcas/v1/#")
        dport = free_udp_port()
        proxy = UdpProxy(dport)
        logs = tmp_path / "daemon"
        cuts = []
        try:
            args = daemon_args(dport, CONFIG, logs, "--depart-at", "0", "--mqtt", b.url)
            with process(args, tmp_path / "d.log") as d:
                wait_for(lambda: log_has(tmp_path / "d.log", "MQTT connected"), 30, "the daemon's MQTT link")
                with process(sitl_args(proxy.port, CONFIG, speedup, *PAST_RESUME), tmp_path / "sitl.log") as s:
                    wait_for(lambda: commands(proxy, M.MAV_CMD_MISSION_START), 60, "the mission start")
                    proxy.faults = LinkFaults(drop=0.2, duplicate=0.05, reorder=0.05, seed=5)
                    time.sleep(330.0 / speedup)  # to about 330 s of flight, before the caution entry at 372 s
                    for _ in range(10):  # over about 100 s of flight, the encounter's
                        cut_s = rng.uniform(1.0, 5.0) / speedup
                        proxy.cut = True
                        time.sleep(cut_s)
                        proxy.cut = False
                        cuts.append(cut_s * speedup)
                        time.sleep(rng.uniform(3.0, 7.0) / speedup)
                    s.wait(timeout=180)
                assert d.poll() is None, "the daemon died"
            time.sleep(1.0)  # the last events to the subscriber
        finally:
            proxy.close()
            sub.close()
    assert len(cuts) == 10 and all(1.0 <= c <= 5.0 for c in cuts)
    total = proxy.forwarded + sum(v for k, v in proxy.fault_counts.items() if k.startswith("dropped"))
    assert proxy.fault_counts["dropped_to"] > 0.15 * total * 0.5, proxy.fault_counts  # the faults were there
    faults_from = (proxy.fault_counts["duplicated_from"], proxy.fault_counts["reordered_from"])
    assert min(faults_from) > 0, proxy.fault_counts
    done = executed(logs)
    ev = events(logs)
    failed = [e for e in ev if e.get("status") == "failed"]
    phases = {e["phase"] for e in ev}
    assert "collision" not in phases, done
    if failed:  # a command unanswered three times: escalated, said at CRITICAL to the ground station
        assert any(sev == M.MAV_SEVERITY_CRITICAL and "FAILED" in text for sev, text in statustexts(proxy)), failed
    else:  # the turn flown; then resumed, or (a turn late by the link's retries) the emergency and the diversion
        diverted = "emergency" in phases and any(d.startswith("DivertTo") for d in done)
        assert done[0].startswith("TurnTo") and (done[-1] == "ResumeRoute" or diverted), done
    st = stats(logs)
    assert st["link"].get("handler_errors", 0) == 0
    dedupe = Dedupe()
    got = [e for e in (dedupe.accept(p) for t, p, _ in sub.received if not t.endswith("/status")) if e]
    seqs = [e["seq"] for e in got if e.get("seq") is not None]
    journal = [json.loads(line) for line in (logs / "mqtt-outbox.jsonl").read_text().splitlines()]
    created = max(r.get("seq", r.get("ack", 0)) for r in journal)
    assert sorted(seqs) == list(range(1, created + 1)) and not dedupe.gaps, (dedupe.gaps, created)
    assert dedupe.duplicates == 0  # nothing published twice, whatever the radio duplicated
    assert all(a != b for a, b in itertools.pairwise(done)), done  # a duplicated ACK: no second "executed"
