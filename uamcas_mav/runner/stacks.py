"""Real flight stacks as SITL processes: ArduCopter, ArduPlane QuadPlane, PX4 with SIH.

Where the binaries are: ``UAMCAS_ARDUPILOT_DIR`` / ``UAMCAS_PX4_DIR``, defaulting to
``../shared/ardupilot`` / ``../shared/px4`` beside the checkout when they exist (the layout of
those folders: their READMEs). Each stack is started in its own working folder on a free
instance number (so several run at once), set to the configuration's speeds where the stack
allows (``vehicle_params``; docs/stacks.md says where it cannot), and stopped by its PID.

Ports, instance ``i``:

| stack | daemon (``--master``) | intruders in (``uamcas emit --to``) | ground station |
|---|---|---|---|
| ArduPilot | SERIAL2, TCP 5763+10i | SERIAL1, TCP 5762+10i | SERIAL0, TCP 5760+10i |
| PX4 | onboard link, UDP to 14540+i | GCS link, UDP 18570+i | the same GCS link |
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Literal

from uamcas_mav.errors import UamcasError
from uamcas_mav.islands import Islands
from uamcas_mav.runner.processes import ROOT

Stack = Literal["ardupilot", "quadplane", "px4"]
STACKS: tuple[Stack, ...] = ("ardupilot", "quadplane", "px4")
ENV = {"ardupilot": "UAMCAS_ARDUPILOT_DIR", "quadplane": "UAMCAS_ARDUPILOT_DIR", "px4": "UAMCAS_PX4_DIR"}
DEFAULT_DIR = {"ardupilot": "ardupilot", "quadplane": "ardupilot", "px4": "px4"}
#: ArduCopter's SITL quad reaches 18.5 m/s at ANGLE_MAX 60 deg and no more (measured); the multicopter's
#: 30.6 m/s is set as WPNAV_SPEED all the same, so the daemon's limit check and the mission agree.
COPTER_ANGLE_MAX_CDEG = 6000


ARDUPILOT_BINARY = {  # binary, --model, defaults file
    "ardupilot": ("arducopter", "+", "copter.parm"),
    "quadplane": ("arduplane", "quadplane", "quadplane.parm"),
}


class StackNotFound(UamcasError):
    """The SITL binaries of a stack are not where the environment says."""


def stack_dir(stack: Stack) -> Path:
    var = ENV[stack]
    given = os.environ.get(var)
    path = Path(given) if given else ROOT.parent / "shared" / DEFAULT_DIR[stack]
    probe = path / ("bin/px4" if stack == "px4" else "bin/arducopter" if stack == "ardupilot" else "bin/arduplane")
    if not probe.exists():
        where = f"{var}={given}" if given else f"{var} is not set and {path} does not exist"
        raise StackNotFound(f"no {stack} SITL: {where} (point {var} at a folder with {probe.relative_to(path)})")
    return path


def vehicle_params(stack: Stack, islands: Islands, configuration: str) -> dict[str, float]:
    """The configuration's speeds in the stack's parameters, plus what a scripted flight needs."""
    c = islands.configurations[configuration]
    if stack == "ardupilot":
        return {
            "ADSB_TYPE": 1, "AVD_ENABLE": 0, "FLTMODE_CH": 0,  # ADS-B in; ArduPilot's own avoidance off
            "WPNAV_SPEED": round(c.cruise_m_s * 100), "WPNAV_SPEED_UP": round(c.climb_m_s * 100),
            "WPNAV_SPEED_DN": round(c.descent_m_s * 100), "ANGLE_MAX": COPTER_ANGLE_MAX_CDEG,
        }  # fmt: skip
    if stack == "quadplane":
        return {
            "ADSB_TYPE": 1, "AVD_ENABLE": 0, "FLTMODE_CH": 0, "Q_GUIDED_MODE": 1,
            "Q_WP_SPEED_UP": round(c.climb_m_s * 100), "Q_WP_SPEED_DN": round(c.descent_m_s * 100),
            "AIRSPEED_CRUISE": QUADPLANE_CRUISE_M_S, "AIRSPEED_MAX": QUADPLANE_CRUISE_M_S + 5,
        }  # fmt: skip
    return {
        # SIH's quad (1 kg, linear drag SIH_KDV 1 N per m/s) balances its 45 deg tilt at 9.8 m/s: a third
        # of that drag lets it cruise at MPC_XY_VEL_MAX's 20 m/s, closer to an air taxi
        "SIH_KDV": PX4_SIH_KDV,
        "MPC_XY_VEL_MAX": PX4_XY_MAX_M_S, "MPC_XY_CRUISE": min(c.cruise_m_s, PX4_XY_MAX_M_S),  # max first: PX4
        # clamps a cruise above the current maximum
        "MPC_Z_VEL_MAX_UP": c.climb_m_s, "MPC_Z_V_AUTO_UP": c.climb_m_s, "MPC_TKO_SPEED": c.climb_m_s,
        "MPC_Z_VEL_MAX_DN": c.descent_m_s, "MPC_Z_V_AUTO_DN": c.descent_m_s, "MPC_LAND_SPEED": 1.0,
    }  # fmt: skip


QUADPLANE_CRUISE_M_S = 34.0  # the SITL QuadPlane flies 34 m/s at most (measured at AIRSPEED_CRUISE 40 and 55)
PX4_XY_MAX_M_S = 20.0  # PX4's MPC_XY_VEL_MAX upper bound
PX4_SIH_KDV = 0.35


@dataclass
class StackProcess:
    stack: Stack
    instance: int
    proc: subprocess.Popen
    workdir: Path
    daemon_url: str
    traffic_in_url: str  # where a detection sensor (``uamcas emit``) sends ADSB_VEHICLE
    gcs_url: str
    system: int
    log: IO[str] = field(repr=False)

    def stop(self) -> None:
        """SIGINT (PX4 and ArduPilot both exit cleanly on it), then SIGKILL after 10 s."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self.log.close()


def _tcp_free(port: int) -> bool:
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _ports(stack: Stack, i: int) -> tuple[list[int], list[int]]:
    """(tcp, udp) ports instance ``i`` binds or is sent to."""
    if stack == "px4":
        return [], [18570 + i, 14580 + i, 14540 + i, 14280 + i, 13030 + i, 19450 + i, *_px4_sensor_ports(i)]
    return [5760 + 10 * i, 5762 + 10 * i, 5763 + 10 * i], [5501 + 10 * i, 9002 + 10 * i, 9003 + 10 * i]


#: PX4's start-up script gives instances above 9 one shared offboard port, so only 0-9 are usable
INSTANCES = {"px4": range(1, 10), "ardupilot": range(1, 40), "quadplane": range(1, 40)}


def _free_instance(stack: Stack, first: int) -> int:
    pool = list(INSTANCES[stack])
    k = pool.index(first) if first in pool else first % len(pool)
    for i in pool[k:] + pool[:k]:
        tcp, udp = _ports(stack, i)
        if all(_tcp_free(p) for p in tcp) and all(_udp_free(p) for p in udp):
            return i
    raise UamcasError(f"no free {stack} SITL instance in {pool[0]}-{pool[-1]}")


def start_stack(
    stack: Stack,
    islands: Islands,
    configuration: str,
    *,
    speedup: float = 10.0,
    workdir: Path | None = None,
    first_instance: int | None = None,
) -> StackProcess:
    """Start a stack on a free instance, wait until its ports are up, return how to reach it."""
    base = stack_dir(stack)
    work = Path(workdir or tempfile.mkdtemp(prefix=f"uamcas-{stack}-"))
    work.mkdir(parents=True, exist_ok=True)
    params = vehicle_params(stack, islands, configuration)
    home = islands.geography.frame
    # spread parallel runs (pytest-xdist workers) over instances; the ports are checked anyway
    pool = INSTANCES[stack]
    start = first_instance if first_instance is not None else pool[os.getpid() % len(pool)]
    last_error = ""
    for _ in range(5):
        i = _free_instance(stack, start)
        log = (work / f"{stack}-{i}.log").open("w")
        if stack == "px4":
            run_dir = work / f"px4-{i}"
            shutil.rmtree(run_dir, ignore_errors=True)
            env = {**os.environ, "PX4_SIM_SPEED_FACTOR": f"{speedup:g}", "PX4_HOME_LAT": f"{home.origin_lat_deg}",
                   "PX4_HOME_LON": f"{home.origin_lon_deg}", "PX4_HOME_ALT": f"{home.origin_alt_amsl_m}"}  # fmt: skip
            cmd = [str(base / "run-sih.sh"), str(run_dir), "-d", "-i", str(i)]
            proc = subprocess.Popen(
                cmd, cwd=work, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True
            )
            sensor, _ = _px4_sensor_ports(i)
            sp = StackProcess(stack, i, proc, work, f"udpin:127.0.0.1:{14540 + i}", f"udpout:127.0.0.1:{sensor}",
                              f"udpout:127.0.0.1:{18570 + i}", i + 1, log)  # fmt: skip
            started = _wait_for(lambda log=log: "Startup script returned successfully" in _text(log), proc, 30)
            if started and _px4_sensor_link(run_dir, i, proc, log):
                return sp
        else:
            parm = work / f"uamcas-{i}.parm"
            parm.write_text("".join(f"{k} {v}\n" for k, v in params.items()))
            binary, model, defaults = ARDUPILOT_BINARY[stack]
            home_arg = f"--home={home.origin_lat_deg},{home.origin_lon_deg},{home.origin_alt_amsl_m},0"
            cmd = [str(base / "bin" / binary), "--model", model, "--speedup", f"{speedup:g}", "-I", str(i), "-w",
                   "--defaults", f"{base / 'params' / defaults},{parm}", home_arg, "--serial0", "tcp:0"]  # fmt: skip
            proc = subprocess.Popen(cmd, cwd=work, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
            sp = StackProcess(stack, i, proc, work, f"tcp:127.0.0.1:{5763 + 10 * i}", f"tcp:127.0.0.1:{5762 + 10 * i}",
                              f"tcp:127.0.0.1:{5760 + 10 * i}", 1, log)  # fmt: skip
            if _wait_for(lambda i=i: not _tcp_free(5763 + 10 * i), proc, 30):
                return sp
        last_error = _text(log)[-2000:]
        sp.stop()
        start = i + 1 if i + 1 in pool else pool[0]
    raise UamcasError(f"{stack} SITL did not start; its last output:\n{last_error}")


def _px4_sensor_ports(i: int) -> tuple[int, int]:
    """(local, remote) UDP ports of the link the ADS-B receiver (``uamcas emit``) feeds on instance ``i``."""
    return 18590 + i, 18600 + i


def _px4_sensor_link(run_dir: Path, i: int, proc: subprocess.Popen, log: IO[str]) -> bool:
    """A MAVLink link of its own for the ADS-B receiver, started in the running PX4 (its ``mavlink start``
    through the instance's command client): PX4 answers a UDP link's last sender only, so a sensor on the
    GCS link would take it from the ground station. Mode minimal: the receiver needs the vehicle's
    position (GLOBAL_POSITION_INT), not the full stream. It is PX4's sixth and last link."""
    local, remote = _px4_sensor_ports(i)
    cmd = [str(run_dir / "bin" / "px4-mavlink"), "--instance", str(i), "start", "-u", str(local), "-o", str(remote),
           "-m", "minimal", "-r", "40000"]  # fmt: skip
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=20)
    ready = f"mode: Minimal, data rate: 40000 B/s on udp port {local}"
    if r.returncode == 0 and _wait_for(lambda: ready in _text(log), proc, 10):
        return True
    log.write(f"uamcas: PX4 sensor link on udp {local} did not start (rc {r.returncode}) {r.stdout}{r.stderr}\n")
    return False


def _text(log: IO[str]) -> str:
    log.flush()
    return Path(log.name).read_text(errors="replace")


def _wait_for(ready, proc: subprocess.Popen, timeout_s: float) -> bool:  # type: ignore[no-untyped-def]
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if proc.poll() is not None:
            return False
        if ready():
            return True
        time.sleep(0.1)
    return False
