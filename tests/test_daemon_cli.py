"""The daemon's command line as an operator meets it: a bad configuration is one clear line and a
non-zero exit before anything starts; SIGINT / SIGTERM mid-flight stop it cleanly (its counters
logged and written, the .tlog whole to its last frame, every event line complete)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest
from pymavlink import mavutil

from tests.daemon_harness import daemon_args, events, free_udp_port, log_has, process, sitl_args, wait_for

BAD = [
    (["--routes", "route1"], "--routes takes two routes"),
    (["--routes", "route1,nosuch"], "--routes: no route nosuch (known: route1, route2)"),
    (["--depart-at", "-5"], "--depart-at -5: a departure time is seconds >= 0"),
    (["--mqtt", "ftp://x"], "'ftp://x': expected mqtt://[USER[:PASSWORD]@]HOST[:PORT] or mqtts://"),
    (["--mqtt", "mqtt://h:1", "--mqtt-ca", "/etc/hostname"], "--mqtt-ca needs an mqtts:// broker URL"),
    (["--islands", "/nonexistent"], "/nonexistent/geography.toml"),
    (["--traffic", "udpin:999.1.1.1:5"], "'999.1.1.1' is neither an IP address nor a host name that resolves"),
    (["--signing-key", "/nonexistent.key"], "/nonexistent.key: No such file or directory"),
    (["--signing-key", "/dev/null"], "/dev/null: empty; put 64 hex digits or a passphrase in it"),
    (["--require-signing"], "--require-signing needs --signing-key FILE"),
    (["--sensor-range", "nan"], "--sensor-range nan: a range is metres > 0"),
]


@pytest.mark.parametrize(("extra", "says"), BAD, ids=[b[1][:24] for b in BAD])
def test_a_bad_configuration_is_one_line_and_exit_2(extra, says, tmp_path) -> None:
    args = [sys.executable, "-m", "uamcas_mav", *daemon_args(free_udp_port(), "multicopter", tmp_path), *extra]
    r = subprocess.run(args, capture_output=True, text=True, timeout=30)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("uamcas: error: ") and says in lines[0], (
        r.stderr
    )
    assert r.stdout == "" and not (tmp_path / "session.tlog").exists()  # nothing started


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_mid_flight_stops_the_daemon_cleanly(sig, tmp_path) -> None:
    port, logs = free_udp_port(), tmp_path / "logs"
    with (
        process(daemon_args(port, "multicopter", logs, "--depart-at", "10"), tmp_path / "daemon.log") as daemon,
        process(sitl_args(port, "multicopter", 20.0), tmp_path / "sitl.log"),
    ):
        wait_for(lambda: any(e["action"] == "mode AUTO" for e in events(logs)), 60, "the flight under way")
        os.kill(daemon.pid, sig)
        assert daemon.wait(10) == 0
    assert log_has(tmp_path / "daemon.log", "stopped: {")
    stats = json.loads((logs / "stats.json").read_text())
    assert stats["flights"] == 1 and stats["flight_phase"] == "airborne"
    assert all(json.loads(line) for line in (logs / "events.jsonl").read_text().splitlines())
    tlog = mavutil.mavlink_connection(str(logs / "session.tlog"))  # whole to its last frame, both sides
    seen = set()
    while (m := tlog.recv_msg()) is not None:
        assert m.get_type() != "BAD_DATA"
        seen.add((m.get_srcComponent(), m.get_type()))
    assert tlog.mav.total_receive_errors == 0
    assert (1, "GLOBAL_POSITION_INT") in seen, seen  # received
    assert {t for c, t in seen if c == 196} >= {"COMMAND_LONG"}, seen  # and sent (its stream requests)


def test_a_sub_command_imports_only_what_it_runs() -> None:
    """Every daemon, SITL and emitter the tools start pays its imports: not matplotlib's for a daemon."""
    probe = ("import sys\nfrom uamcas_mav.cli import main\ntry:\n    main(['daemon', '--help'])\nexcept SystemExit:\n"
             "    pass\nheavy = ('matplotlib', 'sim_vehicles', 'uamcas_mav.campaign')\n"
             "print(sorted(m for m in heavy if m in sys.modules))")  # fmt: skip
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60, check=True)
    assert "--master" in r.stdout and r.stdout.strip().splitlines()[-1] == "[]", r.stdout[-500:]
    everything = subprocess.run([sys.executable, "-m", "uamcas_mav", "--help"], capture_output=True, text=True,
                                timeout=60, check=True).stdout  # fmt: skip
    assert all(c in everything for c in ("daemon", "sitl", "emit", "campaign", "plot", "doctor"))
