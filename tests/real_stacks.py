"""Finding the real SITL binaries for a test: skip with the variable's name when they are missing,
fail instead when ``UAMCAS_REQUIRE_STACKS`` is set (scripts/test sets it whenever ../shared/ardupilot
or ../shared/px4 exists, so that in CI a skip can never hide a broken path)."""

from __future__ import annotations

import os

import pytest

from uamcas_mav.runner.stacks import Stack, StackNotFound, stack_dir

#: ArduPilot's and PX4's own clocks, N x real time (there is no lockstep with outside programs)
SPEEDUP = {"ardupilot": 20.0, "quadplane": 20.0, "px4": 5.0}  # PX4: see docs/stacks.md


def require_stack(stack: Stack) -> None:
    try:
        stack_dir(stack)
    except StackNotFound as exc:
        if os.environ.get("UAMCAS_REQUIRE_STACKS"):
            pytest.fail(f"UAMCAS_REQUIRE_STACKS is set: {exc}")
        pytest.skip(str(exc))


def subsequence(wanted: list[str], seen: list[str]) -> bool:
    """``wanted`` appears in ``seen`` in order (other entries may come between)."""
    it = iter(seen)
    return all(any(w == s for s in it) for w in wanted)
