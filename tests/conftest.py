from __future__ import annotations

import pytest

from uamcas_mav.islands import Islands, load_islands

CONFIGS = ("multicopter", "lift_cruise", "tilt_rotor", "vectored_thrust")


@pytest.fixture(scope="session")
def islands() -> Islands:
    return load_islands()


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Real-stack flights first: each is minutes of the stack's own clock, mostly waiting, so the two
    workers fly them side by side before the CPU-bound lockstep tests start (a long tail otherwise,
    and a starved MAVSDK client beside them)."""
    def order(item: pytest.Item) -> tuple[bool, float]:
        mark = item.get_closest_marker("realstack")
        return mark is None, -float(mark.kwargs.get("wall_s", 0.0)) if mark else 0.0  # the longest first

    items.sort(key=order)
