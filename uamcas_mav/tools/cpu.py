"""One processor for a lockstep pair: the SITL and the daemon it waits on.

The two run strictly one at a time (each waits for the other's datagram), so a second processor
buys them nothing, and costs a wake-up across processors at every handshake: on a VM an
inter-processor interrupt, a hypervisor exit and a cold cache. On one processor the same wake-up is
a context switch. Measured here (bench/README.md, issue 9): the 10-intruder flight's lockstep loop
156x on one processor against 132x spread over two. Pinned only while the flight runs, then put back.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path


def current_cpu() -> int | None:
    """The processor this process last ran on (/proc/self/stat, field 39), None where unknown."""
    try:
        stat = Path("/proc/self/stat").read_text()
        return int(stat.rsplit(")", 1)[1].split()[36])
    except (OSError, IndexError, ValueError):
        return None


def _threads(pid: int) -> list[int]:
    """Every thread of a process (its affinity is each thread's own: the daemon's .tlog writer too)."""
    try:
        return [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return [pid]


@contextlib.contextmanager
def one_cpu(*pids: int) -> Iterator[int | None]:
    """This process and ``pids`` (every thread of each) on the processor this one runs on, for the block.

    Nothing is changed where the process may already use a single processor (a campaign worker given
    its own, ``pin_worker``) or where affinity cannot be set; yields the processor, or None."""
    try:
        allowed = os.sched_getaffinity(0)
    except (AttributeError, OSError):
        yield None
        return
    if len(allowed) <= 1:
        yield None
        return
    cpu = current_cpu()
    if cpu not in allowed:
        cpu = min(allowed)
    pinned: list[int] = []
    try:
        for tid in [*_threads(os.getpid()), *(t for p in pids for t in _threads(p))]:
            with contextlib.suppress(OSError):  # a thread that ended meanwhile
                os.sched_setaffinity(tid, {cpu})
                pinned.append(tid)
        yield cpu
    finally:
        for tid in pinned:
            with contextlib.suppress(OSError):
                os.sched_setaffinity(tid, allowed)


def pin_worker(counter: object) -> None:
    """A campaign worker's initializer: worker k on the k-th allowed processor (round robin), so that
    parallel lockstep flights never share one while another idles."""
    with counter.get_lock():  # type: ignore[attr-defined]
        k = counter.value  # type: ignore[attr-defined]
        counter.value += 1  # type: ignore[attr-defined]
    with contextlib.suppress(AttributeError, OSError):
        allowed = sorted(os.sched_getaffinity(0))
        if len(allowed) > 1:
            os.sched_setaffinity(0, {allowed[k % len(allowed)]})
