"""A stranger speaks to the daemon's ``udpin`` port before its autopilot does (issue 26): garbage, a
well-formed HEARTBEAT of a component that is no autopilot, with signing a HEARTBEAT signed with another
key, and with signing an impostor flooding while the real autopilot is silent for 6 s and comes back
from a new port. Before, the first sender became the peer for good and the CAS never saw its vehicle.
In each flight the daemon flies the real autopilot's encounter (scenario 5 free-running against the
built-in SITL: AUTO, then GUIDED at the drone; the CPA, from the SITL's truth, outside the warning
envelope) and its counters say what it refused."""

from __future__ import annotations

import hashlib
import json
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.daemon_harness import (
    SCENARIO_5,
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
    wait_for,
)
from tests.mqtt_broker import Subscriber, broker
from uamcas_mav.islands import load_islands
from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.signing import Signing
from uamcas_mav.runner.metrics import metrics
from uamcas_mav.scenario import load_scenario

SPEEDUP = 20.0
CONFIG = "vectored_thrust"  # scenario 5: TurnTo right at about 372 s sim, ResumeRoute at 431 s
PAST_RESUME = ("--duration", "520")
KEY_PHRASE, OTHER_PHRASE = "the vehicle's key", "a stranger's key"


def hb(system: int, component: int, autopilot: int, phrase: str | None = None) -> bytes:
    c = Codec(system, component)
    if phrase is not None:
        c.use_signing(Signing(hashlib.sha256(phrase.encode()).digest()), 0, time.time())
    return c.encode(c.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, autopilot, 0, 0, M.MAV_STATE_ACTIVE))


def stranger() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def fly(tmp_path: Path, before: Callable[[int], None], *, signed: bool = False, mqtt: str | None = None,
        during: Callable[[UdpProxy, Path], None] | None = None) -> dict:  # fmt: skip
    """One free-running flight of scenario 5; ``before(daemon_port)`` runs once the daemon listens and
    before the SITL starts; ``during(proxy, logs)`` while it flies. Returns the flight's figures."""
    dport = free_udp_port()
    proxy = UdpProxy(dport)
    logs = tmp_path / "daemon"
    truth = tmp_path / "truth.jsonl"
    key = tmp_path / "vehicle.key"
    key.write_text(KEY_PHRASE + "\n")
    signing = ("--signing-key", str(key)) if signed else ()
    extra = ("--depart-at", "0", *signing, *(("--require-signing",) if signed else ()),
             *(("--mqtt", mqtt) if mqtt else ()))  # fmt: skip
    try:
        with process(daemon_args(dport, CONFIG, logs, *extra), tmp_path / "daemon.log") as daemon:
            wait_for(lambda: log_has(tmp_path / "daemon.log", "listening on"), 30, "the daemon's socket")
            if mqtt:
                wait_for(lambda: log_has(tmp_path / "daemon.log", "MQTT connected"), 30, "the daemon's MQTT link")
            before(dport)
            sitl = sitl_args(proxy.port, CONFIG, SPEEDUP, *PAST_RESUME, "--truth", str(truth), *signing)
            with process(sitl, tmp_path / "sitl.log") as s:
                if during is not None:
                    during(proxy, logs)
                s.wait(timeout=120)
            assert daemon.poll() is None, "the daemon died"
    finally:
        proxy.close()
    islands = load_islands()
    samples = [json.loads(line) for line in truth.read_text().splitlines()]
    result = metrics(islands, load_scenario(SCENARIO_5, islands), CONFIG, True, 0, samples, events(logs))
    result["stats"] = stats(logs)
    return result


def assert_flew_the_encounter(result: dict) -> None:
    ev = result["events"]
    actions = [e["action"] for e in ev]
    assert any(a.startswith("autopilot ") for a in actions), actions  # locked on the SITL
    modes = [a for a in actions if a.startswith("mode ")]
    assert "mode AUTO" in modes and "mode GUIDED" in modes[modes.index("mode AUTO") :], modes
    done = [e["action"] for e in ev if e.get("status") == "executed" and e["phase"] != "ground"]
    assert done and done[0].startswith("TurnTo") and done[-1] == "ResumeRoute", done
    turn = next(e for e in ev if e.get("status") == "executed" and e["action"].startswith("TurnTo"))
    guided = next(e for e in ev if e["action"] == "mode GUIDED")
    assert abs(guided["t_s"] - turn["t_s"]) < 5.0, (guided, turn)  # GUIDED is the turn at the drone
    env = load_islands().configurations[CONFIG].envelope
    assert not result["warning_entered"] and result["cpa_horizontal_m"] > env.warning_m, result["cpa_m"]


def stranger_alert(result: dict) -> dict:
    alerts = [e for e in result["events"] if e["action"] == "stranger"]
    assert len(alerts) == 1, alerts  # once a minute at most
    return alerts[0]


@pytest.mark.slow(wall_s=30)
def test_a_garbage_datagram_first(tmp_path) -> None:
    with broker(tmp_path) as b:
        sub = Subscriber(b.port, "uamcas/v1/#")
        try:
            with stranger() as s:
                where = f"127.0.0.1:{s.getsockname()[1]}"
                result = fly(tmp_path, lambda port: s.sendto(b"hello", ("127.0.0.1", port)), mqtt=b.url)
            time.sleep(1.0)
        finally:
            sub.close()
    assert_flew_the_encounter(result)
    peer = result["stats"]["peer"]["master"]
    assert peer["refused"].get("not_mavlink") == 1 and peer["by_address"][where] == {"not_mavlink": 1}, peer
    alert = stranger_alert(result)
    assert f"1 address sent 1 datagram not MAVLink ({where})" in alert["detail"], alert
    security = [json.loads(p) for t, p, _ in sub.received if t.endswith("/alert")]
    assert any(a["data"]["level"] == "SECURITY" and where in a["data"]["reason"] for a in security), security
    assert log_has(tmp_path / "daemon.log", "SECURITY the autopilot link: before the autopilot")


@pytest.mark.slow(wall_s=30)
def test_a_heartbeat_from_a_component_that_is_no_autopilot_first(tmp_path) -> None:
    def before(port: int) -> None:
        with stranger() as s:  # a companion of the vehicle, and a ground station: well-formed, no autopilot
            s.sendto(hb(1, 196, M.MAV_AUTOPILOT_INVALID), ("127.0.0.1", port))
            s.sendto(hb(255, 190, M.MAV_AUTOPILOT_INVALID), ("127.0.0.1", port))

    result = fly(tmp_path, before)
    assert_flew_the_encounter(result)
    peer = result["stats"]["peer"]["master"]
    assert peer["refused"] == {"not_autopilot": 2}, peer
    assert "2 datagrams without an autopilot HEARTBEAT" in stranger_alert(result)["detail"]


@pytest.mark.slow(wall_s=30)
def test_signed_a_heartbeat_signed_with_another_key_first(tmp_path) -> None:
    def before(port: int) -> None:
        with stranger() as s:  # claims the autopilot, ids and type right, the key wrong; and unsigned
            for _ in range(5):
                s.sendto(hb(1, 1, M.MAV_AUTOPILOT_ARDUPILOTMEGA, OTHER_PHRASE), ("127.0.0.1", port))
            s.sendto(hb(1, 1, M.MAV_AUTOPILOT_ARDUPILOTMEGA), ("127.0.0.1", port))

    result = fly(tmp_path, before, signed=True)
    assert_flew_the_encounter(result)
    peer = result["stats"]["peer"]["master"]
    assert peer["refused"] == {"bad_signature": 5, "unsigned": 1}, peer
    signing = result["stats"]["signing"]["master"]
    assert signing.get("bad_signature", 0) == 0 and signing["signed"] > 1000, signing  # the flight's, all verified
    assert "1 address sent 1 unsigned datagram, 5 datagrams failing the signature" in stranger_alert(result)["detail"]


@pytest.mark.slow(wall_s=40)
def test_signed_an_impostor_floods_while_the_autopilot_is_silent_6_s_then_it_comes_back(tmp_path) -> None:
    """After the lock-on, the link goes silent for 6 s (the proxy drops both ways) while another address
    floods autopilot HEARTBEATs signed with another key; the autopilot comes back from a new port."""
    flooded = {"n": 0}
    ports: dict[str, int] = {}

    def during(proxy: UdpProxy, logs: Path) -> None:
        wait_for(lambda: commands(proxy, M.MAV_CMD_MISSION_START), 30, "the mission start")
        ports["before"] = proxy.daemon_side.getsockname()[1]
        stop = threading.Event()

        def flood() -> None:
            frame = hb(1, 1, M.MAV_AUTOPILOT_ARDUPILOTMEGA, OTHER_PHRASE)
            with stranger() as s:
                while not stop.is_set():
                    s.sendto(frame, proxy.daemon_addr)
                    flooded["n"] += 1
                    time.sleep(0.002)

        t = threading.Thread(target=flood)
        t.start()
        try:
            proxy.cut = True
            time.sleep(6.0)
            ports["after"] = proxy.new_port()
            proxy.cut = False
            wait_for(lambda: log_has(proxy_log, "link restored"), 10, "the autopilot back")
            time.sleep(1.0)
        finally:
            stop.set()
            t.join()

    proxy_log = tmp_path / "daemon.log"
    result = fly(tmp_path, lambda port: None, signed=True, during=during)
    assert_flew_the_encounter(result)
    assert ports["after"] != ports["before"]
    s = result["stats"]
    peer = s["peer"]["master"]
    assert peer["peer"] == f"127.0.0.1:{ports['after']}", peer  # earned again, from the new port
    # the impostor's HEARTBEATs: failing the signature, those past 50 a second not even looked into; the
    # autopilot's own telemetry from its new port until its next HEARTBEAT: no autopilot HEARTBEAT in it
    back = peer["by_address"].pop(f"127.0.0.1:{ports['after']}", {})
    assert set(back) <= {"not_autopilot"}, back
    (impostor,) = peer["by_address"].values()
    assert impostor["bad_signature"] >= 50 and set(impostor) <= {"bad_signature", "not_examined"}, impostor
    assert s["link"]["peer_earned"] == 2 and s["link"]["peer_released"] == 1, s["link"]
    assert s["link_losses"] == 1 and flooded["n"] > 1000
    actions = [e["action"] for e in result["events"]]
    assert actions.index("link lost") < actions.index("link restored")
    # while the link was up, the impostor was an alert, as before (its frames never taken)
    assert s["daemon"]["impostor_heartbeats"] >= 1 and "impostor" in actions
    assert s["signing"]["master"].get("bad_signature", 0) == 0, s["signing"]
