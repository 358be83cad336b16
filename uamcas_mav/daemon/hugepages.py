"""The daemon's heap on transparent huge pages: a shorter decision on a processor whose caches are cold.

The decision's path (a report entering the caution envelope, the engine's step, the guided command)
runs once per encounter, so its code and data are never in the caches when it runs: every object it
touches is a cache miss, and on a virtual machine a TLB miss too, each walking two sets of page
tables (bench/README.md, issue 9). Python's own allocator takes memory in 1 MiB arenas, which the
kernel backs with 4 KiB pages; glibc's ``malloc`` asked for huge pages (``glibc.malloc.hugetlb=1``,
glibc 2.35 and newer; older ones ignore the tunable) gets 2 MiB ones where the kernel offers them
(``/sys/kernel/mm/transparent_hugepage/enabled``: ``always`` or ``madvise``). Both are settings of the
interpreter's start, so ``uamcas daemon`` starts the interpreter again (``execve``: the same process,
the same PID) with ``PYTHONMALLOC=malloc`` and that tunable. ``UAMCAS_HUGE_PAGES=0`` keeps Python's
allocator; a ``PYTHONMALLOC`` already set is left as it is.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

OPT_OUT = "UAMCAS_HUGE_PAGES"
TUNABLE = "glibc.malloc.hugetlb=1"
THP = Path("/sys/kernel/mm/transparent_hugepage/enabled")


def offered() -> bool:
    """The kernel backs a heap that asks with transparent huge pages."""
    try:
        return "[never]" not in THP.read_text()
    except OSError:
        return False


def environment(env: dict[str, str]) -> dict[str, str] | None:
    """The environment to start the daemon's interpreter with, or None: as it is."""
    if env.get(OPT_OUT) == "0" or "PYTHONMALLOC" in env or not offered():
        return None
    tunables = env.get("GLIBC_TUNABLES")
    return {**env, "PYTHONMALLOC": "malloc", "GLIBC_TUNABLES": f"{tunables}:{TUNABLE}" if tunables else TUNABLE}


def restart_on_huge_pages() -> None:
    """Replace this process by the same command on huge pages (returns only where there is nothing to do)."""
    if sys.platform != "linux":
        return
    env = environment(dict(os.environ))
    if env is not None:
        sys.stdout.flush()
        sys.stderr.flush()
        os.execve(sys.executable, [sys.executable, *sys.orig_argv[1:]], env)


def heap() -> dict[str, Any]:
    """What the daemon's ``stats.json`` says of its heap: the allocator, and how much is on huge pages."""
    out: dict[str, Any] = {"allocator": os.environ.get("PYTHONMALLOC", "pymalloc")}
    try:
        for line in Path("/proc/self/smaps_rollup").read_text().splitlines():
            if line.startswith("AnonHugePages:"):
                out["anon_huge_kb"] = int(line.split()[1])
    except OSError:
        pass
    return out
