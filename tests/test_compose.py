"""docker-compose.yml: valid for docker-compose, and every service's exact command run as a process,
wired as compose wires it (service names -> loopback, container paths -> a temporary folder, the
ports free ones through the file's own variables), each health check run as compose would run it.
The image build and a real `docker-compose up` are tests/test_docker.py's."""

from __future__ import annotations

import getpass
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from tests.daemon_harness import free_udp_port, wait_for
from tests.mqtt_broker import MOSQUITTO, free_tcp_port
from tests.real_stacks import require_stack
from uamcas_mav.islands import load_islands
from uamcas_mav.runner.processes import stop
from uamcas_mav.runner.stacks import stack_dir, vehicle_params

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = shutil.which("docker-compose")
SERVICES = {"mosquitto", "sitl", "cas"}
PROFILES = {"ardupilot", "cas-ardupilot", "emit-ardupilot", "mavproxy"}


def resolved(env: dict[str, str], *profiles: str, files: tuple[str, ...] = ()) -> dict:
    """The file (with ``files`` over it) as docker-compose resolves it (variables substituted, anchors
    merged)."""
    if COMPOSE is None:
        pytest.fail("docker-compose is missing: the README's test command installs it (Debian docker-compose)")
    over = [a for f in files for a in ("-f", str(ROOT / f))]
    args = [COMPOSE, "-f", str(ROOT / "docker-compose.yml"), *over, *(a for p in profiles for a in ("--profile", p)),
            "config"]  # fmt: skip
    r = subprocess.run(args, capture_output=True, text=True, timeout=60, env={**os.environ, **env}, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return yaml.safe_load(r.stdout)


def test_compose_file_is_valid_and_names_its_services() -> None:
    config = resolved({}, "ardupilot", "mavproxy")
    assert set(config["services"]) == SERVICES | PROFILES
    s = config["services"]
    assert s["cas"]["depends_on"]["mosquitto"]["condition"] == "service_healthy"
    for name in ("sitl", "cas", "cas-ardupilot"):  # a health check that means something: a fresh status file
        assert s[name]["healthcheck"]["test"][:3] == ["CMD", "uamcas", "health"], name
    assert s["cas"]["healthcheck"]["test"][-1] == "--require-link"
    assert {"uamcas-logs", "mosquitto-data"} <= set(config["volumes"])
    assert "--gcs" in s["sitl"]["command"] and "udpout:host.docker.internal:14550" in s["sitl"]["command"]
    # the ArduCopter profile flies with the parameters uamcas run --stack gives it
    parm = dict(line.split() for line in (ROOT / "docker/arducopter-uamcas.parm").read_text().splitlines()
                if line.strip() and not line.startswith("#"))  # fmt: skip
    want = vehicle_params("ardupilot", load_islands(), "multicopter")
    assert {k: float(v) for k, v in parm.items()} == {k: float(v) for k, v in want.items()}


def as_process(cmd: list[str], logs: Path) -> list[str]:
    """A service's command on this machine: compose's service names are loopback here."""
    names = r"(udpout:|tcp:|mqtts?://|@)(cas|mosquitto|sitl|ardupilot|host\.docker\.internal):"
    # ("$$" is compose's escaped "$": `config` prints it escaped)
    out = [re.sub(names, r"\g<1>127.0.0.1:", a).replace("/logs", str(logs)).replace("$$", "$") for a in cmd]
    if out[0] == "uamcas":
        return [sys.executable, "-m", "uamcas_mav", *out[1:]]
    if out[0] == "mavproxy.py":  # installed beside this Python (the image's PATH has it)
        return [str(Path(sys.executable).parent / "mavproxy.py"), *out[1:]]
    return out


@pytest.mark.slow(wall_s=20)
def test_every_service_command_runs_as_a_process_wired_the_same_way(tmp_path) -> None:
    port = {"cas": free_udp_port(), "mqtt": free_tcp_port(), "gcs": free_udp_port()}
    env = {"UAMCAS_CAS_PORT": str(port["cas"]), "UAMCAS_MQTT_PORT": str(port["mqtt"]),
           "UAMCAS_GCS_PORT": str(port["gcs"]), "UAMCAS_GCS_HOST": "127.0.0.1", "UAMCAS_SPEEDUP": "20"}  # fmt: skip
    s = resolved(env, "mavproxy")["services"]
    logs = tmp_path / "logs"
    logs.mkdir()
    # mosquitto with the repo's config: only where it listens and keeps its data differ outside a container
    conf = (ROOT / "docker/mosquitto.conf").read_text()
    conf = conf.replace("listener 1883", f"listener {port['mqtt']} 127.0.0.1")
    conf = conf.replace("/mosquitto/data/", f"{tmp_path}/")
    (tmp_path / "mosquitto.conf").write_text(conf)
    assert s["mosquitto"]["command"][:2] == ["mosquitto", "-c"]
    procs: list[subprocess.Popen] = []

    def start(name: str, cmd: list[str]) -> None:
        with (tmp_path / f"{name}.log").open("w") as fh:  # stdin a pipe kept open: compose's tty for MAVProxy
            procs.append(subprocess.Popen(cmd, cwd=ROOT, stdout=fh, stderr=subprocess.STDOUT, text=True,
                                          stdin=subprocess.PIPE, env={**os.environ, "PYTHONUNBUFFERED": "1"}))

    def healthy(name: str) -> bool:
        test = s[name]["healthcheck"]["test"]
        assert test[0] == "CMD"
        return subprocess.run(as_process(test[1:], logs), capture_output=True, timeout=20).returncode == 0

    try:
        start("mosquitto", [MOSQUITTO, "-c", str(tmp_path / "mosquitto.conf")])
        wait_for(lambda: healthy("mosquitto"), 20, "mosquitto's health check")
        start("cas", as_process(s["cas"]["command"], logs))
        assert not healthy("cas")  # no autopilot yet: unhealthy, though the process runs
        (logs / "mavproxy").mkdir()  # the volume's folder (in the image, the user's)
        start("mavproxy", as_process(s["mavproxy"]["command"], logs))  # the profile: between the SITL and a GCS
        start("sitl", as_process(s["sitl"]["command"], logs))
        wait_for(lambda: healthy("sitl") and healthy("cas"), 30, "the SITL's and the daemon's health checks")
        events = logs / "cas" / "events.jsonl"
        wait_for(lambda: events.exists() and "took off on the cleared route" in events.read_text(), 60, "take-off")
        assert "MQTT connected" in (tmp_path / "cas.log").read_text()
        # the MAVProxy service shows the vehicle and, with the CAS module, the companion's own lines
        console = tmp_path / "mavproxy.log"
        wait_for(lambda: "CAS 1:196: UAM-CAS: DepartOnRoute route1" in console.read_text(), 30, "MAVProxy's console")
        assert "Detected vehicle 1:1" in console.read_text() and (logs / "mavproxy" / "mav.tlog").stat().st_size > 0
        assert all(p.poll() is None for p in procs)
        stop(procs.pop(3))  # the SITL gone: the daemon's link is lost and its check turns red
        time.sleep(1.0)
        wait_for(lambda: not healthy("cas"), 15, "the daemon unhealthy without its autopilot")
    finally:
        for p in reversed(procs):
            stop(p)


def test_the_secure_variant_runs_as_processes_with_tls_and_passwords(tmp_path) -> None:
    """docker/secure.yml over the file: mosquitto with docker/mosquitto-secure.conf and the ACL, the
    credentials from scripts/mqtt-credentials; its health check (TLS up, anonymous refused) and the
    daemon's exact command (mqtts, the CA, the password file) against it: connected, publishing as sys1."""
    creds = tmp_path / "mqtt"
    r = subprocess.run([str(ROOT / "scripts/mqtt-credentials"), str(creds), "mosquitto", "sys1:vehicle-secret",
                        "ops:ops-secret"], capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 0, r.stderr
    (creds / "sys1.password").write_text("vehicle-secret")
    port = {"cas": free_udp_port(), "mqtts": free_tcp_port()}
    env = {"UAMCAS_CAS_PORT": str(port["cas"]), "UAMCAS_MQTT_CREDENTIALS": str(creds)}
    s = resolved(env, files=("docker/secure.yml",))["services"]
    mounts = {}  # container path -> here, from the resolved volumes
    for name in ("mosquitto", "cas"):
        for v in s[name]["volumes"]:  # "SOURCE:TARGET[:ro]" (docker-compose 1) or a mapping (2)
            source, target = (v["source"], v["target"]) if isinstance(v, dict) else v.split(":")[:2]
            if source.startswith("/"):  # a bind mount, not a named volume
                mounts[target] = source
    assert mounts["/mosquitto/config/mosquitto.conf"] == str(ROOT / "docker/mosquitto-secure.conf")
    assert mounts["/run/uamcas/sys1.password"] == str(creds / "sys1.password")
    logs = tmp_path / "logs"
    logs.mkdir()

    def here(argv: list[str]) -> list[str]:
        out = []
        for a in as_process(argv, logs):
            for inside, outside in sorted(mounts.items(), key=lambda kv: -len(kv[0])):
                a = a.replace(inside, outside)
            out.append(a.replace("/mosquitto/certs/", f"{creds}/").replace("8883", str(port["mqtts"])))
        return out

    conf = (ROOT / "docker/mosquitto-secure.conf").read_text()
    outside = {
        "/mosquitto/config/passwd": str(creds / "passwd"), "/mosquitto/config/acl": str(ROOT / "docker/mosquitto.acl"),
        "/mosquitto/certs/": f"{creds}/", "/mosquitto/data/": f"{tmp_path}/",
        "listener 8883": f"listener {port['mqtts']} 127.0.0.1",
    }  # fmt: skip
    for inside, there in outside.items():
        conf = conf.replace(inside, there)
    (tmp_path / "mosquitto.conf").write_text(conf + f"user {getpass.getuser()}\n")  # stay us (tests/mqtt_broker.py)
    procs: list[subprocess.Popen] = []

    def healthy() -> bool:
        test = s["mosquitto"]["healthcheck"]["test"]
        assert test[0] == "CMD-SHELL"
        cmd = here(["sh", "-c", test[1].replace("-h localhost", "-h 127.0.0.1")])
        return subprocess.run(cmd, capture_output=True, timeout=20).returncode == 0

    try:
        with (tmp_path / "mosquitto.log").open("w") as fh:
            procs.append(subprocess.Popen([MOSQUITTO, "-c", str(tmp_path / "mosquitto.conf")], stdout=fh,
                                          stderr=subprocess.STDOUT))  # fmt: skip
        wait_for(healthy, 20, "the secure broker's health check")
        cas = here(s["cas"]["command"])
        assert "mqtts://sys1@127.0.0.1:" + str(port["mqtts"]) in cas
        with (tmp_path / "cas.log").open("w") as fh:
            procs.append(subprocess.Popen(cas, cwd=ROOT, stdout=fh, stderr=subprocess.STDOUT))
        wait_for(lambda: "MQTT connected" in (tmp_path / "cas.log").read_text(), 30, "the daemon on the secure broker")
        assert "error" not in (tmp_path / "cas.log").read_text().lower()
    finally:
        for p in reversed(procs):
            stop(p)


@pytest.mark.realstack(wall_s=120)
def test_the_ardupilot_profile_runs_as_processes_and_flies(tmp_path) -> None:
    """Profile `ardupilot`: the ArduCopter binary (the volume from UAMCAS_ARDUPILOT_DIR) with the repo's
    parameter file, its daemon departing by itself and the intruders' emitter, as compose starts them;
    the binary's health check, then the daemon's, the take-off and the emitter following it."""
    require_stack("ardupilot")
    s = resolved({"UAMCAS_SPEEDUP": "20"}, "ardupilot")["services"]
    logs = tmp_path / "logs"
    logs.mkdir()
    mounts = {"/ardupilot/": f"{stack_dir('ardupilot')}/",
              "/etc/uamcas/arducopter-uamcas.parm": str(ROOT / "docker/arducopter-uamcas.parm")}  # fmt: skip

    def cmd(name: str, argv: list[str]) -> list[str]:
        out = as_process(argv, logs)
        for inside, here in mounts.items():
            out = [a.replace(inside, here) for a in out]
        return [sys.executable if a == "python3" else a for a in out]

    def healthy(name: str) -> bool:
        test = s[name]["healthcheck"]["test"]
        return subprocess.run(cmd(name, test[1:]), capture_output=True, timeout=20).returncode == 0

    procs: list[subprocess.Popen] = []

    def start(name: str, cwd: Path) -> None:
        with (tmp_path / f"{name}.log").open("w") as fh:
            procs.append(subprocess.Popen(cmd(name, s[name]["command"]), cwd=cwd, stdout=fh,
                                          stderr=subprocess.STDOUT, text=True, start_new_session=True))  # fmt: skip

    try:
        assert s["ardupilot"]["working_dir"] == "/logs"
        start("ardupilot", logs)
        wait_for(lambda: healthy("ardupilot"), 30, "ArduCopter's health check (its SERIAL2 port)")
        start("cas-ardupilot", ROOT)
        start("emit-ardupilot", ROOT)
        wait_for(lambda: healthy("cas-ardupilot"), 30, "the daemon's health check")
        log = tmp_path / "cas-ardupilot.log"
        # the flight up and the drone coming (the avoidance itself, same daemon and emitter against the
        # same ArduCopter: tests/test_real_stacks.py)
        wait_for(lambda: "took off on the cleared route" in log.read_text(), 90, "the daemon's departure")
        wait_for(lambda: "emitter following" in (tmp_path / "emit-ardupilot.log").read_text(), 30, "the emitter")
        text = log.read_text()
        assert "autopilot: ArduCopter" in text and "DepartOnRoute route1" in text, text[-2000:]
        assert all(p.poll() is None for p in procs), [p.args[:2] for p in procs if p.poll() is not None]
    finally:
        for p in reversed(procs):
            stop(p)
