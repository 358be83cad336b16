"""Processors for a lockstep pair: the SITL and the daemon it waits on.

The two run strictly one at a time (each waits for the other's datagram), so a second processor
buys them nothing, and costs a wake-up across processors at every handshake: on a VM an
inter-processor interrupt, a hypervisor exit and a cold cache. On one processor the same wake-up is
a context switch. Measured here (bench/README.md, issue 9): the 10-intruder flight's lockstep loop
156x on one processor against 132x spread over two. Pinned only while the flight runs, then put back.

With ``--busy-wait`` the pair never sleeps, so there is no wake-up to save: each gets a processor of
its own (``two_cpus``) and polls for the other's datagram.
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
    cpus = _choose(1)
    if cpus is None:
        yield None
        return
    with _pinned({tid: cpus[0] for tid in [*_threads(os.getpid()), *(t for p in pids for t in _threads(p))]}):
        yield cpus[0]


@contextlib.contextmanager
def two_cpus(*pids: int) -> Iterator[tuple[int, int] | None]:
    """This process on the processor it runs on, ``pids`` (every thread of each) on another, for the
    block: a pair that busy-waits for each other's datagrams (``uamcas run --busy-wait``) must never
    share one, where each would spin through the time the other needs. Yields (this one's, theirs), or
    None where fewer than two processors are allowed or affinity cannot be set (nothing changed)."""
    cpus = _choose(2)
    if cpus is None:
        yield None
        return
    mine, theirs = cpus
    assign = {tid: mine for tid in _threads(os.getpid())}
    assign.update({tid: theirs for p in pids for tid in _threads(p)})
    with _pinned(assign):
        yield mine, theirs


def _affinity() -> set[int] | None:
    """The processors this process may run on; None where affinity cannot be asked (nor set)."""
    try:
        return os.sched_getaffinity(0)
    except (AttributeError, OSError):
        return None


def allowed_cpus() -> set[int]:
    """The processors this process may run on (all of them where that cannot be asked)."""
    allowed = _affinity()
    return allowed if allowed is not None else set(range(os.cpu_count() or 1))


def _choose(n: int) -> tuple[int, ...] | None:
    """``n`` (1 or 2) allowed processors, the one this process runs on first; None where only one is."""
    allowed = _affinity()
    if allowed is None or len(allowed) < 2:  # nothing to choose (a campaign worker's own, or the machine's)
        return None
    cpu = current_cpu()
    if cpu not in allowed:
        cpu = min(allowed)
    return (cpu, *sorted(allowed - {cpu})[: n - 1])


@contextlib.contextmanager
def _pinned(assign: dict[int, int]) -> Iterator[None]:
    """Each thread on its processor for the block, then back to what this process may use."""
    allowed = os.sched_getaffinity(0)
    pinned: list[int] = []
    try:
        for tid, cpu in assign.items():
            with contextlib.suppress(OSError):  # a thread that ended meanwhile
                os.sched_setaffinity(tid, {cpu})
                pinned.append(tid)
        yield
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
    allowed = sorted(_affinity() or ())
    if len(allowed) > 1:
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, {allowed[k % len(allowed)]})
