"""How the daemon is paced: two implementations of one interface, as SimPy's ``Environment`` and
``RealtimeEnvironment`` are the same model on two clocks.

- ``Lockstep`` (``--lockstep``, the built-in SITL): every TIMESYNC request is one step at the sim time;
  everything the daemon sends goes out before its answer; time-outs, link loss and the heartbeat run on
  sim time inside the step, so a loaded machine cannot change a run.
- ``FreeRunning`` (a real autopilot, or the SITL in real or accelerated time): a step per burst of new
  input, at the autopilot's time; messages leave at once; time-outs and link loss on the monotonic
  clock (a round trip takes wall time whatever the autopilot's speed-up), a 1 Hz housekeeping tick.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from uamcas_mav.mavlink.udp import BUSY_WAIT_S, FREE_BUSY_WAIT_S, MAX_BURST_S


@dataclass
class Lockstep:
    name = "lockstep"
    #: the daemon's own heartbeat, link watch and own-state check run in each step, on sim time
    housekeeping_in_step = True
    #: a step per TIMESYNC, never per burst of input
    steps_per_burst = False
    #: a burst ends with the sim's steps, never by the wall clock
    burst_s: float | None = None
    t_s: float = 0.0  # the sim time of the last TIMESYNC request

    def poll_s(self, busy_wait: bool) -> float:
        return BUSY_WAIT_S if busy_wait else 0.0

    def clock(self) -> float:
        """Of command, stream, mission time-outs and link loss: sim time (a stalled machine is a paused
        simulation, not a lost link)."""
        return self.t_s


@dataclass
class FreeRunning:
    name = "free-running"
    housekeeping_in_step = False
    steps_per_burst = True
    burst_s: float | None = MAX_BURST_S

    def poll_s(self, busy_wait: bool) -> float:
        return FREE_BUSY_WAIT_S if busy_wait else 0.0

    def clock(self) -> float:
        return time.monotonic()


Pacing = Lockstep | FreeRunning
