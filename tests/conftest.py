from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from uamcas_mav.islands import Islands, load_islands

CONFIGS = ("multicopter", "lift_cruise", "tilt_rotor", "vectored_thrust")


@pytest.fixture(scope="session")
def islands() -> Islands:
    return load_islands()


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The long flights first, the longest first (``realstack`` or ``slow`` with ``wall_s``): each is
    minutes of a clock running at a fixed speed-up, mostly waiting, so the workers fly them side by
    side while the CPU-bound tests fill in around them (a long tail otherwise)."""

    def order(item: pytest.Item) -> float:
        mark = item.get_closest_marker("realstack") or item.get_closest_marker("slow")
        return -float(mark.kwargs.get("wall_s", 1.0)) if mark else 0.0

    items.sort(key=order)


@pytest.fixture(autouse=True)
def _batch_yields_the_cpu(request: pytest.FixtureRequest) -> Iterator[None]:
    """A ``batch`` test (CPU-bound and deterministic: lockstep runs, in-process campaigns) runs niced,
    and so do the processes it starts: a free-running flight on another worker, whose verdict depends
    on a daemon that keeps up with its clock, gets the CPU first. As root only (CI): a user cannot
    lower a niceness again, and a niced worker would slow the next flight it runs."""
    if request.node.get_closest_marker("batch") is None or os.geteuid() != 0:
        yield
        return
    before = os.getpriority(os.PRIO_PROCESS, 0)
    os.setpriority(os.PRIO_PROCESS, 0, before + 10)
    try:
        yield
    finally:
        os.setpriority(os.PRIO_PROCESS, 0, before)
