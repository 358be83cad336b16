"""The compose stack up for real: a Docker engine started here with --bridge=none --iptables=false
(no bridge network: traffic stays on loopback), the services on host networking through
docker/host-network.yml, the base image built from Debian packages (debootstrap + docker import, as
no image can be pulled) and passed as the Dockerfile's BASE, the project as wheels built here. The
SITL flies scenario 5, the daemon in its container avoids the drone, its manoeuvre reaches a subscriber
on the host, every health check turns green. Everything started is stopped by PID / by compose."""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from tests.daemon_harness import free_udp_port, wait_for
from tests.mqtt_broker import Subscriber, free_tcp_port

ROOT = Path(__file__).resolve().parents[1]
TOOLS = {"dockerd": "docker.io", "docker": "docker.io", "debootstrap": "debootstrap",
         "docker-compose": "docker-compose"}  # fmt: skip
pytestmark = [pytest.mark.xdist_group("docker"), pytest.mark.slow(wall_s=130)]


def need_tools() -> None:
    missing = [f"{t} (Debian {pkg})" for t, pkg in TOOLS.items() if shutil.which(t) is None]
    if missing:
        pytest.fail("missing: " + ", ".join(missing) + "; the README's test command installs them")


def run(cmd: list[str], env: dict[str, str], timeout: float, **kw) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout, cwd=ROOT, **kw)
    assert r.returncode == 0, f"{' '.join(cmd[:3])}: {r.stdout[-1500:]}{r.stderr[-1500:]}"
    return r


def test_the_stack_comes_up_in_containers_and_avoids(tmp_path) -> None:
    need_tools()
    short = Path(tempfile.mkdtemp(prefix="uamcas-dk-", dir="/tmp"))  # unix sockets: at most 108 bytes of path
    sock = short / "d.sock"
    env = {**os.environ, "DOCKER_HOST": f"unix://{sock}"}
    dockerd = subprocess.Popen(
        ["dockerd", "--bridge=none", "--iptables=false", "--ip6tables=false", "--host", f"unix://{sock}",
         "--data-root", str(tmp_path / "data"), "--exec-root", str(short / "x"),
         "--pidfile", str(tmp_path / "dockerd.pid")],
        stdout=(tmp_path / "dockerd.log").open("w"), stderr=subprocess.STDOUT, start_new_session=True,
    )  # fmt: skip
    project = f"uamcas{os.getpid()}"
    files = ["-p", project, "-f", "docker-compose.yml", "-f", "docker/host-network.yml", "-f", str(tmp_path / "t.yml")]
    try:
        wait_for(lambda: subprocess.run(["docker", "info"], env=env, capture_output=True).returncode == 0, 60,
                 "dockerd up")  # fmt: skip
        # the base image from Debian packages: python3 for the project, mosquitto for the broker's service;
        # the debootstrapped tree is kept as a tarball in the user's cache (keyed by what it holds), so a
        # second run on the same machine imports it instead of fetching the packages again
        packages = "python3,python3-venv,mosquitto,mosquitto-clients"
        cached = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "uamcas-mav" / (
            "bookworm-minbase-" + hashlib.sha256(packages.encode()).hexdigest()[:12] + ".tar")
        if not cached.exists():
            rootfs = tmp_path / "rootfs"
            run(["debootstrap", "--variant=minbase", f"--include={packages}", "bookworm", str(rootfs),
                 "http://deb.debian.org/debian"], env, 900)  # fmt: skip
            (rootfs / "mosquitto" / "data").mkdir(parents=True)
            run(["chroot", str(rootfs), "chown", "mosquitto:mosquitto", "/mosquitto/data"], env, 30)
            cached.parent.mkdir(parents=True, exist_ok=True)
            part = cached.with_suffix(".part")
            run(["tar", "-C", str(rootfs), "-cf", str(part), "."], env, 300)
            part.replace(cached)
        with cached.open("rb") as tar:
            run(["docker", "import", "-", f"{project}-base:bookworm"], env, 300, stdin=tar)
        shutil.rmtree(build := ROOT / "build" / "wheels", ignore_errors=True)
        run([sys.executable, "-m", "pip", "wheel", "--quiet", "--wheel-dir", str(build), "."], env, 600)
        mqtt, cas, gcs = free_tcp_port(), free_udp_port(), free_udp_port()
        conf = (ROOT / "docker/mosquitto.conf").read_text().replace("listener 1883", f"listener {mqtt} 127.0.0.1")
        (tmp_path / "mosquitto.conf").write_text(conf)
        mount = f"{tmp_path}/mosquitto.conf:/mosquitto/config/mosquitto.conf:ro"
        (tmp_path / "t.yml").write_text(f"services:\n  mosquitto:\n    volumes:\n      - {mount}\n")
        env.update(UAMCAS_BASE=f"{project}-base:bookworm", UAMCAS_MOSQUITTO_IMAGE=f"{project}-base:bookworm",
                   UAMCAS_TAG=project, UAMCAS_MQTT_PORT=str(mqtt), UAMCAS_CAS_PORT=str(cas),
                   UAMCAS_GCS_PORT=str(gcs), UAMCAS_GCS_HOST="127.0.0.1", UAMCAS_SPEEDUP="20")  # fmt: skip
        run(["docker-compose", *files, "build"], env, 600)
        sub = None
        try:
            run(["docker-compose", *files, "up", "-d"], env, 300)

            def health(service: str) -> str:
                ids = run(["docker-compose", *files, "ps", "-q", service], env, 60).stdout.split()
                r = subprocess.run(["docker", "inspect", "-f", "{{.State.Health.Status}}", *ids], env=env,
                                   capture_output=True, text=True)  # fmt: skip
                return r.stdout.strip()

            wait_for(lambda: all(health(s) == "healthy" for s in ("mosquitto", "sitl", "cas")), 120, "all healthy")
            sub = Subscriber(mqtt, "uamcas/v1/+/manoeuvre")  # an operations centre on the host

            def cas_log() -> str:
                return run(["docker-compose", *files, "logs", "--no-color", "cas"], env, 60).stdout

            wait_for(lambda: "DescendAndHover to 218.8 m above V1" in cas_log(), 180, "the avoidance")
            log = cas_log()
            assert "(666.8 m AMSL) accepted" in log and "MQTT connected to mosquitto:" in log
            wait_for(lambda: any(b"DescendAndHover" in p for _, p, _ in sub.received), 30, "MQTT on the host")
        finally:
            if sub is not None:
                sub.close()
            subprocess.run(["docker-compose", *files, "down", "-v", "--remove-orphans"], env=env, cwd=ROOT,
                           capture_output=True, timeout=120)  # fmt: skip
    finally:
        os.killpg(dockerd.pid, signal.SIGTERM)  # dockerd stops its containerd and what is left
        try:
            dockerd.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(dockerd.pid, signal.SIGKILL)
            dockerd.wait()
        for mount in reversed(Path("/proc/mounts").read_text().splitlines()):  # dockerd's netns bind mount
            point = mount.split()[1]
            if point.startswith((str(tmp_path), str(short))):
                subprocess.run(["umount", "-l", point], capture_output=True, timeout=30)
        shutil.rmtree(short, ignore_errors=True)
