"""``uamcas run SCENARIO --stack ardupilot|quadplane|px4``: a scenario flown against a real flight
stack's SITL, with the daemon free-running beside it and ``uamcas emit`` sending the intruders into
the stack's ADS-B input, as on a real vehicle. The result is ``uamcas run``'s JSON: CPA from the
autopilot's reported position and the emitter's truth.

Where the daemon's tracks come from (``traffic``): the autopilot's forwarded ADS-B traffic (the
emitter sends into the stack), the daemon's own ``--traffic`` input (``direct``), or both at once
(de-duplicated by ICAO address).

Who starts the flight: the daemon's own departure (``--depart-at``, default), or — ``gcs_start`` —
a ground station (pymavlink) that uploads and starts the mission while the daemon only watches and
acquires the flight at take-off. Without CAS the ground station always starts it.

``until_passed`` ends the flight once the encounter is over (a baseline without CAS needs its CPA,
not the landing): then there is no destination and no flight time.

``air_delay_s`` needs a reference flight on the same stack (the real vehicle does not fly the
configuration's speeds, so the in-process reference would not do): pass ``reference_s``, the flight
time of the same route without CAS; otherwise it is null.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any, Literal

from uamcas_mav.errors import UamcasError
from uamcas_mav.islands import Islands
from uamcas_mav.mavlink.route_mission import Convention, route_mission, stack_mission
from uamcas_mav.mavlink.signing import load_key
from uamcas_mav.peers import gcs
from uamcas_mav.peers.emit import READY
from uamcas_mav.runner.launch import daemon_routes, start_logged, wait_listening
from uamcas_mav.runner.metrics import metrics
from uamcas_mav.runner.processes import free_udp_port, stop
from uamcas_mav.runner.stacks import Stack, StackProcess, start_stack, vehicle_params
from uamcas_mav.scenario import load_scenario

Traffic = Literal["autopilot", "direct", "both"]
CONVENTION: dict[Stack, Convention] = {"ardupilot": "ardupilot", "quadplane": "ardupilot_vtol", "px4": "px4"}
MAX_FLIGHT_SIM_S = 4500.0


def fly_on_stack(
    islands: Islands,
    scenario_path: Path,
    configuration: str,
    stack: Stack,
    *,
    cas: bool = True,
    gcs_start: bool = False,
    seed: int = 0,
    speedup: float = 10.0,
    workdir: Path | None = None,
    reference_s: float | None = None,
    traffic: Traffic = "autopilot",
    until_passed: bool = False,
    pilot: list[str] | None = None,
    signing_key: Path | None = None,
) -> dict[str, Any]:
    """``pilot``: a program on the GCS link in place of the built-in ground station (an encounter
    script, ``scenarios/encounters/``); ``{connect}`` in it becomes the link's MAVSDK URL. It starts
    the flight when ``gcs_start`` is set or there is no CAS; otherwise the daemon departs and the
    program only watches (a script's ``--watch``). When the flight ends at the encounter
    (``until_passed``) it gets SIGINT, to judge what it saw. Its exit code and last verdict line are
    in the result (``pilot_rc``, ``pilot_verdict``).

    ``signing_key``: a signed flight (ArduPilot): the key set in the autopilot with SETUP_SIGNING on
    its SERIAL0 before anything else, the daemon (``--require-signing``) and the emitter signing with it."""
    scenario = load_scenario(scenario_path, islands)
    work = Path(workdir or tempfile.mkdtemp(prefix=f"uamcas-run-{stack}-"))
    work.mkdir(parents=True, exist_ok=True)
    truth, events = work / "truth.jsonl", work / "daemon" / "events.jsonl"
    started = time.monotonic()
    if signing_key is not None and stack == "px4":
        raise UamcasError("px4: signing is not wired here (ArduPilot's SETUP_SIGNING is)")
    signed = [] if signing_key is None else ["--signing-key", str(signing_key)]
    sp = start_stack(stack, islands, configuration, speedup=speedup, workdir=work)
    procs: list[subprocess.Popen] = []
    try:
        if signing_key is not None:
            gcs.setup_signing(sp.gcs_url, load_key(signing_key))
        if stack == "px4":  # PX4 takes its parameters over MAVLink; its onboard link is free until the daemon binds it
            conn = gcs.connect(sp.daemon_url)
            try:
                # PX4's offboard-loss time is its own clock's: at a speed-up it is that much shorter in wall
                # time. Scaled, the daemon keeps the wall-time budget a real PX4 gives it at 1x (1 s); a
                # loaded CI run at 5x lost OFFBOARD to POSCTL with the default (200 ms of wall time)
                loss = {"COM_OF_LOSS_T": min(60.0, 1.0 * speedup)}
                gcs.set_params(conn, {**vehicle_params(stack, islands, configuration), **loss})
            finally:
                conn.close()
        to = [sp.traffic_in_url] if traffic != "direct" or not cas else []
        if cas:
            depart = [] if gcs_start else ["--depart-at", str(scenario.departure_s)]
            direct = []
            if traffic != "autopilot":
                port = free_udp_port()
                direct, to = ["--traffic", f"udpin:127.0.0.1:{port}"], [*to, f"udpout:127.0.0.1:{port}"]
            args = ["daemon", "--master", sp.daemon_url, "--config", configuration, "--routes", daemon_routes(scenario),
                    "--log-dir", str(events.parent), *depart, *direct,
                    *(signed and [*signed, "--require-signing"])]  # fmt: skip
            procs.append(start_logged(args, work / "daemon.log"))
            wait_listening(work / "daemon.log", procs[-1])
        emit = ["emit", str(scenario_path), *(a for u in to for a in ("--to", u)), "--ownship", sp.traffic_in_url,
                "--config", configuration, "--seed", str(seed), "--system", str(sp.system), "--truth", str(truth),
                "--until-passed" if until_passed else "--until-landed", *signed]  # fmt: skip
        emitter = start_logged(emit, work / "emit.log")
        procs.append(emitter)
        _wait_text(work / "emit.log", READY, emitter)
        flight_s = 2 * MAX_FLIGHT_SIM_S / speedup + 120
        if pilot is not None:
            cmd = [a.replace("{connect}", mavsdk_url(sp.gcs_url)) for a in pilot]
            with (work / "pilot.log").open("w") as fh:
                procs.append(pilot_proc := subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, text=True))
            _ground_station_priority(pilot_proc.pid)
        elif not cas or gcs_start:
            items = stack_mission(route_mission(islands.geography, scenario.route), CONVENTION[stack])
            gcs.fly_mission(sp.gcs_url, items)
        _wait_flight(emitter, work / "daemon.log" if cas else None, flight_s, work, pilot_proc if pilot else None)
        if pilot is not None:
            if until_passed and pilot_proc.poll() is None:
                pilot_proc.send_signal(signal.SIGINT)  # the encounter is over: judge it
            pilot_rc = pilot_proc.wait(timeout=120)  # it judges the landing it has just seen
    finally:
        for p in reversed(procs):
            stop(p)
        sp.stop()
    samples = [json.loads(line) for line in truth.read_text().splitlines()]
    ev = [json.loads(line) for line in events.read_text().splitlines()] if events.exists() else []
    result = metrics(islands, scenario, configuration, cas, seed, samples, ev)
    result.update(_stack_keys(sp, result, reference_s, time.monotonic() - started, ev))
    if pilot is not None:
        lines = (work / "pilot.log").read_text().splitlines()
        verdicts = [x for x in lines if x.startswith(("PASS ", "FAIL "))]
        result.update(pilot_rc=pilot_rc, pilot_verdict=verdicts[-1] if verdicts else (lines[-1] if lines else ""))
    (work / "result.json").write_text(json.dumps(result, indent=1) + "\n")
    return result


def mavsdk_url(url: str) -> str:
    """The same link in MAVSDK's spelling: ``tcp:H:P`` -> ``tcpout://H:P``, ``udpin:H:P`` -> ``udpin://H:P``."""
    kind, rest = url.split(":", 1)
    return f"{'tcpout' if kind == 'tcp' else kind}://{rest}"


#: daemon log lines after which the flight will not happen: give up at once, not at the time-out
NO_FLIGHT = ("mission upload refused", "mission start MISSION_START", "arming COMPONENT_ARM_DISARM", "flight postponed")


#: the pilot program's nice value where this user may raise its priority (root: CI)
PILOT_NICE = -10


def _ground_station_priority(pid: int) -> None:
    """A ground station has a computer of its own; here it shares two with the SITL, the daemon and, in
    CI, other tests. Starved, its UDP socket overflows at a SITL's speed-up (PX4's GCS link at 5x: 1,928
    datagrams lost in one loaded flight, a STATUSTEXT among them). Raised before its threads start,
    which inherit it; left as it is where the user may not."""
    with contextlib.suppress(PermissionError):
        os.setpriority(os.PRIO_PROCESS, pid, PILOT_NICE)


def _wait_flight(
    emitter: subprocess.Popen, daemon_log: Path | None, timeout_s: float, work: Path, pilot: subprocess.Popen | None
) -> None:
    """Until the emitter has seen the landing (or the encounter pass), or the pilot program has ended
    (its verdict is in: a script's ``--until-resumed``, or a failure); a loaded machine runs a stack
    slower than its speed-up, hence the margin."""
    end = time.monotonic() + timeout_s
    while emitter.poll() is None and (pilot is None or pilot.poll() is None):
        if time.monotonic() > end:
            raise UamcasError(f"no landing within {timeout_s:.0f} s of wall time; see {work}")
        if daemon_log is not None and any(s in daemon_log.read_text() for s in NO_FLIGHT):
            raise UamcasError(f"the flight did not start; see {daemon_log}")
        time.sleep(2.0)


def _stack_keys(
    sp: StackProcess, result: dict[str, Any], reference_s: float | None, wall_s: float, events: list[dict[str, Any]]
) -> dict[str, Any]:
    flight = result["flight_time_s"]
    air = None if reference_s is None or flight is None else flight - reference_s
    modes = [e["action"].removeprefix("mode ") for e in events if e["action"].startswith("mode ")]
    return {
        "mode": f"mavlink:{sp.stack}",
        "air_delay_s": air,
        "total_delay_s": None if air is None or result["ground_delay_s"] is None else result["ground_delay_s"] + air,
        "reference_flight_s": reference_s,
        "modes": modes,
        "wall_s": round(wall_s, 1),
    }


def _wait_text(log: Path, text: str, proc: subprocess.Popen, timeout_s: float = 30.0) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise UamcasError(f"{log.stem} exited early; see {log}")
        if text in log.read_text():
            return
        time.sleep(0.05)
    raise UamcasError(f"{log.stem} did not come up within {timeout_s:.0f} s; see {log}")
