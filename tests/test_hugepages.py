"""``uamcas daemon`` starts its interpreter again on huge pages (``daemon/hugepages.py``): the same
process, glibc's allocator asked for transparent huge pages; opted out, or with PYTHONMALLOC already
chosen, it is left as it is."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest

from uamcas_mav.daemon import hugepages
from uamcas_mav.daemon.app import LISTENING
from uamcas_mav.runner.processes import free_udp_port, start_uamcas, stop


@pytest.fixture
def thp(tmp_path, monkeypatch) -> Path:
    path = tmp_path / "enabled"
    path.write_text("always [madvise] never\n")
    monkeypatch.setattr(hugepages, "THP", path)
    return path


def test_the_environment_it_restarts_with(thp) -> None:
    env = hugepages.environment({"PATH": "/bin"})
    assert env == {"PATH": "/bin", "PYTHONMALLOC": "malloc", "GLIBC_TUNABLES": "glibc.malloc.hugetlb=1"}
    kept = hugepages.environment({"GLIBC_TUNABLES": "glibc.malloc.arena_max=2"})
    assert kept is not None and kept["GLIBC_TUNABLES"] == "glibc.malloc.arena_max=2:glibc.malloc.hugetlb=1"
    assert hugepages.environment({"UAMCAS_HUGE_PAGES": "0"}) is None
    assert hugepages.environment({"PYTHONMALLOC": "pymalloc"}) is None  # chosen already (and after the restart)
    thp.write_text("always madvise [never]\n")
    assert hugepages.environment({}) is None  # the kernel offers none
    thp.unlink()
    assert hugepages.environment({}) is None


def _heap_of_a_daemon(tmp_path: Path, env: dict[str, str]) -> tuple[dict, str]:
    port = free_udp_port()
    tmp_path.mkdir(parents=True)
    log = tmp_path / "daemon.log"
    saved = dict(os.environ)
    os.environ.update(env)
    try:
        with log.open("w") as fh:
            proc = start_uamcas(["daemon", "--master", f"udpin:127.0.0.1:{port}", "--config", "multicopter",
                                 "--log-dir", str(tmp_path / "logs")], fh)  # fmt: skip
    finally:
        os.environ.clear()
        os.environ.update(saved)
    try:
        end = time.monotonic() + 30.0
        while LISTENING not in log.read_text():  # its signal handlers are in: a stop writes stats.json
            assert proc.poll() is None and time.monotonic() < end, log.read_text()[-2000:]
            time.sleep(0.1)
        environ = Path(f"/proc/{proc.pid}/environ").read_bytes().split(b"\0")  # the PID started: the daemon
    finally:
        stop(proc)
    return json.loads((tmp_path / "logs/stats.json").read_text())["heap"], b"PYTHONMALLOC=malloc" in environ


def test_the_daemon_runs_on_huge_pages(tmp_path) -> None:
    """Where the kernel offers them (this machine's does; where not, the daemon starts as it is)."""
    heap, restarted = _heap_of_a_daemon(tmp_path / "on", {})
    if hugepages.offered():
        assert restarted and heap["allocator"] == "malloc" and heap["anon_huge_kb"] > 0, heap
    else:
        assert not restarted and heap["allocator"] == "pymalloc", heap
    heap, restarted = _heap_of_a_daemon(tmp_path / "off", {"UAMCAS_HUGE_PAGES": "0"})
    assert not restarted and heap["allocator"] == "pymalloc", heap
