"""``uamcas doctor`` as an operator runs it: against the SITL's stock CAS port (HEARTBEAT only until
asked), against nothing, and against a real mosquitto and a closed port."""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import time

from tests.daemon_harness import free_udp_port, process
from tests.mqtt_broker import broker, free_tcp_port
from uamcas_mav import __version__


def doctor(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uamcas_mav", "doctor", *args], capture_output=True, text=True,
                          timeout=60)  # fmt: skip


def test_version() -> None:
    r = subprocess.run([sys.executable, "-m", "uamcas_mav", "--version"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0 and r.stdout.strip() == f"uamcas {__version__}"


def test_doctor_on_the_sitl_finds_the_stack_asks_for_the_streams_and_times_its_clock(tmp_path) -> None:
    port = free_udp_port()
    sitl = ["sitl", "--config", "multicopter", "--speedup", "10", "--cas", f"udpout:127.0.0.1:{port}",
            "--no-link", "gcs", "--no-link", "api", "--duration", "3000"]  # fmt: skip
    with process(sitl, tmp_path / "sitl.log"):
        r = doctor("--master", f"udpin:127.0.0.1:{port}", "--listen", "3", "--json")
    assert r.returncode == 0, r.stdout + r.stderr
    report = json.loads(r.stdout)
    link = report["link"]
    assert link["autopilot"] == "ArduCopter" and link["mode"] == "LOITER" and not link["armed"]
    assert "GLOBAL_POSITION_INT" not in link["streams"]  # a stock port: HEARTBEAT only until asked
    after = link["streams_after_request"]
    assert 8.0 < after["GLOBAL_POSITION_INT"] < 12.0 and 0.5 < after["SYS_STATUS"] < 1.5  # per autopilot second
    assert 9.0 < link["clock"]["speed"] < 11.0  # --speedup 10
    assert link["link"]["lost"] == 0 and link["link"]["crc_errors"] == 0
    assert report["problems"] == [] and report["versions"]["uamcas"] == __version__


def test_doctor_says_what_is_wrong_and_exits_1(tmp_path) -> None:
    with broker(tmp_path) as b:
        r = doctor("--master", f"udpin:127.0.0.1:{free_udp_port()}", "--listen", "1", "--mqtt", b.url,
                   "--no-request")  # fmt: skip
        assert f"broker {b.url}: reachable" in r.stdout
    assert r.returncode == 1
    assert re.search(r"^PROBLEM: no autopilot: udpin:127.0.0.1:\d+: no autopilot HEARTBEAT", r.stdout, re.M), r.stdout
    closed = f"mqtt://127.0.0.1:{free_tcp_port()}"
    r = doctor("--mqtt", closed)
    assert r.returncode == 1 and f"PROBLEM: broker {closed}: " in r.stdout and "NOT reachable" in r.stdout


def test_doctor_names_a_stranger_that_spoke_before_the_autopilot(tmp_path) -> None:
    """What the daemon would refuse on its port before its autopilot earned the peer: a SECURITY problem."""
    port = free_udp_port()
    args = ["doctor", "--master", f"udpin:127.0.0.1:{port}", "--listen", "10", "--json", "--no-request"]
    proc = subprocess.Popen([sys.executable, "-m", "uamcas_mav", *args], stdout=subprocess.PIPE, text=True)
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:
            stranger.bind(("127.0.0.1", 0))
            for _ in range(30):  # while the doctor starts and binds the port: some arrive, some are refused
                stranger.sendto(b"hello", ("127.0.0.1", port))
                time.sleep(0.1)
            where = f"127.0.0.1:{stranger.getsockname()[1]}"
        sitl = ["sitl", "--config", "multicopter", "--speedup", "10", "--cas", f"udpout:127.0.0.1:{port}",
                "--no-link", "gcs", "--no-link", "api", "--duration", "3000"]  # fmt: skip
        with process(sitl, tmp_path / "sitl.log"):
            out, _ = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
    report = json.loads(out)
    assert report["link"]["autopilot"] == "ArduCopter", report  # found all the same
    (security,) = [p for p in report["problems"] if p.startswith("SECURITY")]
    assert re.fullmatch(rf"SECURITY: before the autopilot, 1 address sent \d+ datagrams? not MAVLink \({where}\): "
                        "the daemon refuses them, but they are on its port", security), security  # fmt: skip
    assert proc.returncode == 1
