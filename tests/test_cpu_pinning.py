"""A lockstep pair on one processor (``uamcas_mav.runner.cpu``), or on two when it busy-waits: pinned for
the block, every thread of the other process too, and put back; campaign workers each on their own."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor

from uamcas_mav.runner.cpu import current_cpu, one_cpu, pin_worker, two_cpus

CHILD = "import threading, time; threading.Thread(target=time.sleep, args=(30,), daemon=True).start(); time.sleep(30)"


def _affinities(pid: int) -> list[set[int]]:
    return [os.sched_getaffinity(int(t)) for t in os.listdir(f"/proc/{pid}/task")]


@contextlib.contextmanager
def _child_with_a_thread() -> Iterator[subprocess.Popen]:
    """Another process with a second thread running (each thread has an affinity of its own)."""
    child = subprocess.Popen([sys.executable, "-c", CHILD])
    try:
        deadline = time.monotonic() + 10
        while len(os.listdir(f"/proc/{child.pid}/task")) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        yield child
    finally:
        child.kill()
        child.wait()


def test_the_pair_shares_one_processor_for_the_block_and_gets_its_own_back() -> None:
    before = os.sched_getaffinity(0)
    with _child_with_a_thread() as child:
        child_before = _affinities(child.pid)
        with one_cpu(child.pid) as cpu:
            if len(before) == 1:  # nothing to choose between: left as it is
                assert cpu is None and os.sched_getaffinity(0) == before
            else:
                assert cpu in before
                assert os.sched_getaffinity(0) == {cpu}
                assert _affinities(child.pid) == [{cpu}] * len(child_before)  # the thread too
        assert os.sched_getaffinity(0) == before
        assert _affinities(child.pid) == child_before


def test_a_busy_pair_gets_a_processor_each_and_its_own_back() -> None:
    """``uamcas run --busy-wait``: the two poll, so they must never share one."""
    before = os.sched_getaffinity(0)
    with _child_with_a_thread() as child:
        child_before = _affinities(child.pid)
        with two_cpus(child.pid) as cpus:
            if len(before) < 2:  # nothing to spread over: left as it is
                assert cpus is None and os.sched_getaffinity(0) == before
            else:
                assert cpus is not None
                mine, theirs = cpus
                assert mine != theirs and {mine, theirs} <= before
                assert os.sched_getaffinity(0) == {mine}
                assert _affinities(child.pid) == [{theirs}] * len(child_before)  # its thread too
        assert os.sched_getaffinity(0) == before
        assert _affinities(child.pid) == child_before


def test_current_cpu_is_one_this_process_may_run_on() -> None:
    assert current_cpu() in os.sched_getaffinity(0)


def _where() -> tuple[int, set[int]]:
    time.sleep(0.3)  # both workers get a task
    return os.getpid(), os.sched_getaffinity(0)


def test_campaign_workers_each_get_their_own_processor() -> None:
    allowed = sorted(os.sched_getaffinity(0))
    with ProcessPoolExecutor(2, initializer=pin_worker, initargs=(multiprocessing.Value("i", 0),)) as pool:
        seen = dict(f.result() for f in [pool.submit(_where) for _ in range(4)])
    cpus = sorted(next(iter(a)) for a in seen.values())
    assert len(seen) == 2 and all(len(a) == 1 for a in seen.values())
    assert cpus == (allowed[:2] if len(allowed) > 1 else allowed * 2)
