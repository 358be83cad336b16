"""Busy-waiting (``uamcas run --busy-wait``, ``uamcas daemon --busy-wait``): a link that polls for a while
after each datagram and then sleeps again, a daemon that polls for 5 ms in lockstep and for 250 ms
free-running, and a clear refusal on a link it cannot poll (the pair's two processors: ``test_cpu_pinning``;
the same flight: ``test_run_e2e``)."""

from __future__ import annotations

import asyncio
import selectors
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.endpoint import parse_endpoint
from uamcas_mav.mavlink.udp import BUSY_WAIT_S, FREE_BUSY_WAIT_S, UdpLink
from uamcas_mav.runner.processes import free_udp_port, start_uamcas, stop


class RecordingSelector(selectors.DefaultSelector):
    """The event loop's selector, noting when it was asked to wait and for how long."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[tuple[float, float | None]] = []

    def select(self, timeout: float | None = None):  # type: ignore[no-untyped-def]
        self.calls.append((time.monotonic(), timeout))
        return super().select(timeout)


def _selects_around_a_datagram(window_s: float) -> tuple[float, list[tuple[float, float | None]]]:
    """One datagram into a link; when it was handled, and every select of the loop after it."""
    selector = RecordingSelector()
    loop = asyncio.SelectorEventLoop(selector)
    port = free_udp_port()
    handled: list[float] = []

    async def main() -> None:
        link = UdpLink(parse_endpoint(f"udpin:127.0.0.1:{port}"), Codec(1, 196), lambda m, _: None, "master",
                       busy_wait_s=window_s)  # fmt: skip
        link.on_burst = lambda: handled.append(time.monotonic())
        async with link:
            await asyncio.sleep(0.05)
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
                tx.sendto(Codec(1, 1).encode(Codec(1, 1).mav.heartbeat_encode(2, 3, 0, 0, 4)), ("127.0.0.1", port))
                await asyncio.sleep(window_s + 0.1)

    try:
        loop.run_until_complete(main())
    finally:
        loop.close()
    assert len(handled) == 1
    return handled[0], [c for c in selector.calls if c[0] >= handled[0]]


@pytest.mark.parametrize("window_s", [BUSY_WAIT_S, 0.03])
def test_a_busy_link_polls_for_its_window_after_a_datagram_then_sleeps_again(window_s: float) -> None:
    handled, calls = _selects_around_a_datagram(window_s)
    asleep = [i for i, (_, t) in enumerate(calls) if t is None or t > 0.05]  # until the test's own timer
    # Polled through the window: the loop was never asked to sleep before it had passed. Counted by the
    # clock, not by the polls, which a loaded machine (CI's parallel workers) may deschedule for most of it.
    assert asleep and calls[asleep[0]][0] >= handled + window_s
    during = sum(t == 0 for at, t in calls[: asleep[0]] if at < handled + window_s)
    assert during >= 2
    after = [timeout for at, timeout in calls if at >= handled + window_s]
    asleep = [i for i, t in enumerate(after) if t is None or t > 0.05]
    # A few polls late at most (the window starts when the poller runs, a little after the burst's
    # callback): far fewer than in the window itself, as a longer window would poll (CI once saw 47).
    assert asleep and asleep[0] <= max(20, during // 2), (asleep[0], during)
    assert sum(t == 0 for t in after[asleep[0] :]) <= 5  # and not polling any more


def test_a_link_without_busy_wait_sleeps_between_datagrams() -> None:
    _, calls = _selects_around_a_datagram(0.0)
    polls = sum(timeout == 0 for _, timeout in calls)  # the loop's own ready callbacks: a few
    assert len(calls) < 20 and polls <= 5


def test_the_daemon_refuses_to_busy_wait_on_a_stream_link() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "uamcas_mav", "daemon", "--master", "tcp:127.0.0.1:5760", "--config", "multicopter",
         "--busy-wait"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert out.returncode != 0 and "--busy-wait polls a UDP link" in out.stderr, out.stderr[-500:]


def test_run_refuses_to_busy_wait_where_nothing_would_poll() -> None:
    scenario = str(Path(__file__).resolve().parents[1] / "scenarios/airborne/05_drone_headon_predictable.toml")
    for extra in (["--no-cas"], ["--mode", "inprocess"], ["--stack", "px4"]):
        out = subprocess.run([sys.executable, "-m", "uamcas_mav", "run", scenario, "--config", "multicopter",
                              "--busy-wait", *extra], capture_output=True, text=True, timeout=60)  # fmt: skip
        assert out.returncode != 0 and "--busy-wait is for the built-in SITL's lockstep" in out.stderr, extra


@pytest.mark.parametrize(("lockstep", "window_ms"), [(True, BUSY_WAIT_S * 1000), (False, FREE_BUSY_WAIT_S * 1000)])
def test_the_daemon_polls_for_a_lockstep_turn_or_through_a_sensor_s_gaps(tmp_path, lockstep, window_ms) -> None:
    """Free-running, 5 ms slept through a 10 Hz sensor's 8 ms gaps, and the next decision was taken cold."""
    assert FREE_BUSY_WAIT_S > 0.1 > BUSY_WAIT_S  # a sensor's sweep period, a lockstep peer's turn
    log = tmp_path / "daemon.log"
    args = ["daemon", "--master", f"udpin:127.0.0.1:{free_udp_port()}", "--config", "multicopter", "--busy-wait"]
    with log.open("w") as out:
        proc = start_uamcas(args + (["--lockstep"] if lockstep else []), out)
        try:
            deadline = time.monotonic() + 30
            while "listening on" not in log.read_text() and time.monotonic() < deadline and proc.poll() is None:
                time.sleep(0.1)
        finally:
            stop(proc)
    assert f"busy-waiting {window_ms:.0f} ms after each datagram)" in log.read_text(), log.read_text()[-1000:]
