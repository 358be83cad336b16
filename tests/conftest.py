from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from uamcas_mav.islands import Islands, load_islands

CONFIGS = ("multicopter", "lift_cruise", "tilt_rotor", "vectored_thrust")


@pytest.fixture(scope="session")
def islands() -> Islands:
    return load_islands()


#: the free-running flights (``realstack``, ``slow``) share two lanes, never more than two at once
#: whatever the number of workers (a third flight beside two others starved them in a full run on
#: three workers: PX4 fell out of OFFBOARD, MAVProxy lost the alerts' datagram). The lanes are the
#: xdist groups the PX4 and Docker flights have anyway (xdist joins every group a test names).
LANES = ("px4", "docker")


def _flight(item: pytest.Item) -> pytest.Mark | None:
    return item.get_closest_marker("realstack") or item.get_closest_marker("slow")


def _wall(item: pytest.Item) -> float:
    mark = _flight(item)
    return float(mark.kwargs.get("wall_s", 1.0)) if mark else 0.0


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The long flights first, the longest first (``wall_s``): each is minutes of a clock running at a
    fixed speed-up, mostly waiting. Every flight goes to one of the two lanes, balanced by ``wall_s``
    (the lanes' own flights first); the CPU-bound tests fill the workers in around them. Every worker
    collects the same items in the same order, so every worker finds the same lanes."""
    items.sort(key=lambda item: -_wall(item))
    load = dict.fromkeys(LANES, 0.0)
    free = []
    for item in items:
        if _flight(item) is None:
            continue
        groups = {m.args[0] for m in item.iter_markers("xdist_group")}
        lane = next((g for g in LANES if g in groups), None)
        if lane is None:
            free.append(item)
        else:
            load[lane] += _wall(item)
    for item in free:  # the longest first: a greedy balance
        lane = min(LANES, key=lambda name: load[name])
        load[lane] += _wall(item)
        item.add_marker(pytest.mark.xdist_group(lane))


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
