"""The README's daemon-beside-SITL recipe, run as written: its two command lines are read from the
README itself (a change there is tested here), with only the port made free and the daemon bound to
loopback, as every test is. The daemon must avoid the head-on drone: its DescendAndHover accepted
by the SITL (the resume is the other tests')."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.daemon_harness import free_udp_port, log_has

ROOT = Path(__file__).resolve().parents[1]


def readme_commands() -> list[list[str]]:
    """The shell lines of the README, continuation lines joined, comments dropped."""
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```sh\n(.*?)```", text, re.S)
    lines = " ".join(blocks).replace("\\\n", " ").splitlines()
    return [shlex.split(line, comments=True) for line in lines if line.strip()]


@pytest.mark.slow(wall_s=36)
def test_the_readme_recipe_avoids_the_headon_drone(tmp_path) -> None:
    cmds = readme_commands()
    daemon = next(c for c in cmds if c[:2] == [".venv/bin/uamcas", "daemon"] and "udpin:0.0.0.0:14541" in c)
    sitl = next(c for c in cmds if c[:2] == [".venv/bin/uamcas", "sitl"] and "udpout:127.0.0.1:14541" in c)
    assert "--depart-at" in daemon and "--scenario" in sitl  # what makes it fly an encounter
    port = str(free_udp_port())

    def as_run(cmd: list[str]) -> list[str]:
        args = [a.replace("0.0.0.0:14541", f"127.0.0.1:{port}").replace("127.0.0.1:14541", f"127.0.0.1:{port}")
                for a in cmd[1:]]  # fmt: skip
        return [sys.executable, "-m", "uamcas_mav", *args]

    log = tmp_path / "daemon.log"
    procs = []
    try:
        with log.open("w") as out, (tmp_path / "sitl.log").open("w") as sitl_out:
            procs.append(subprocess.Popen(as_run(daemon), cwd=ROOT, stdout=out, stderr=subprocess.STDOUT))
            procs.append(subprocess.Popen(as_run(sitl), cwd=ROOT, stdout=sitl_out, stderr=subprocess.STDOUT))
            end = time.monotonic() + 180.0
            while time.monotonic() < end and not log_has(log, "DescendAndHover to 218.8 m above V1"):
                assert all(p.poll() is None for p in procs), log.read_text()[-2000:]
                time.sleep(1.0)
    finally:
        for p in procs:
            p.terminate()
            p.wait(10)
    text = log.read_text()
    assert re.search(r"tactical DescendAndHover to 218\.8 m above V1 \(666\.8 m AMSL\) accepted", text), text[-3000:]
    assert "took off on the cleared route" in text  # --depart-at 10: the daemon's own departure
