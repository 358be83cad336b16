from __future__ import annotations

import pytest

from uamcas_mav.islands import Islands, load_islands

CONFIGS = ("multicopter", "lift_cruise", "tilt_rotor", "vectored_thrust")


@pytest.fixture(scope="session")
def islands() -> Islands:
    return load_islands()
