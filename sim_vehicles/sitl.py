"""The SITL runner: one simulated vehicle, its intruders and detection sensor, over MAVLink/UDP.

One explicit pipeline per physics step (BlueSky ``Traffic.update`` style): vehicle physics,
intruder truth, then the sensor at its own rate (ADSB_VEHICLE from component 156), then the
autopilot's telemetry streams. Time is one integer tick counter times ``dt_s``; real time is a
pacing policy on top (``speedup``), which reports overruns instead of silently lagging.

Lockstep (``lockstep_peers``): after a step that sent a registered companion anything, the
autopilot sends it TIMESYNC(tc1=0, ts1=sim time in ns), the last frame of the step's one datagram;
the next step is taken only when each companion told something has answered TIMESYNC(tc1 != 0,
ts1 = that same value), which a companion sends once it has handled everything the step produced
(and sent whatever it wanted to send in reply, which UDP on loopback delivers before the answer).
A step that told a companion nothing is not waited on: the companion has nothing new to act on,
and everything it sends goes out with an answer, so it cannot miss a step it would have acted in
(its timers run on the sim times it is told, at 10 Hz while the position stream runs). A
companion that stays silent for ``lockstep_timeout_s`` of wall time is dropped from the lockstep,
logged and counted, so a dead companion cannot hang the run. Without registered companions
lockstep runs as fast as the CPU allows.

Speculation (``speculation="on"``, ``uamcas run --busy-wait``: the SITL and the companion each on a
processor of its own): while the companion works on step k, the SITL takes the steps up to the next
handshake ahead, their frames held. If the answer brings nothing but what cannot change a step (the
TIMESYNC answer; what the autopilot does not act on: HEARTBEAT, STATUSTEXT, COLLISION), those steps
are the ones the SITL would have taken after it, and their frames go out at once. Anything else (a
command, a mission item, a request) undoes them: the state is put back, the held frames dropped, the
messages handled as they would have been, and the steps taken again. The state is put back from a
checkpoint (a ``Snapshot``) taken every ``checkpoint_every`` handshakes, and brought forward to step k
by replaying what happened since (the steps, the messages handled) with nothing sent: a snapshot
costs as much as a step, an undo is rare. The flight is the same, frame for frame
(``tests/test_lockstep_speculation.py``, with every speculative step undone too); the pair works at
once instead of in turn. ``"undo"`` undoes every speculative step, replayed from a checkpoint up to
``checkpoint_every`` handshakes old: the test of the snapshot and the replay.

Routing (MAVLink): a message addressed to this vehicle (target system 1, component 0 or 1) is
consumed; every other message received on one link is forwarded to the others, so a GCS sees the
CAS daemon's STATUSTEXT and COLLISION and the daemon sees the GCS's commands to it.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import selectors
import time
from collections import Counter
from contextlib import AsyncExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_vehicles.autopilot import STREAM_CLASSES, Autopilot, acts_on
from sim_vehicles.emitter import adsb_frames, adsb_messages
from sim_vehicles.intruders import IntruderSet
from sim_vehicles.placement import intruder_specs
from sim_vehicles.sensor import DetectionSensor
from sim_vehicles.snapshot import Snapshot
from uamcas_mav.islands import Islands
from uamcas_mav.mavlink.batch import datagrams
from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.endpoint import Endpoint
from uamcas_mav.mavlink.signing import Signing, timestamp_of
from uamcas_mav.mavlink.udp import UdpLink
from uamcas_mav.scenario import Scenario

SYSTEM = 1
AUTOPILOT_COMPONENT = 1
SENSOR_COMPONENT = mavlink.MAV_COMP_ID_ADSB
#: In lockstep the loop runs this often (other tasks, what arrived between handshakes); the handshakes
#: themselves wait on the sockets directly: a loop iteration per step costs as much as a step's physics
YIELD_EVERY_STEPS = 10
SPECULATION = ("off", "on", "undo")
#: handshakes a speculation checkpoint serves before a new one is taken: a snapshot costs ~100 us here
#: (as much as a step), an undo replays up to this many handshakes (~60 us of steps each)
CHECKPOINT_EVERY = 16
_log = logging.getLogger("sitl")


@dataclass
class TruthSample:
    t_s: float
    own: tuple[float, float, float]
    intruders: np.ndarray  # (n, 3) positions
    landed: bool = True


@dataclass
class _Step:
    """A step taken, its frames held until the uncork: whether it landed, whom it told, its TIMESYNC."""

    landed: bool
    told: list[str]
    ts_ns: int


@dataclass
class _Checkpoint:
    """Speculation's way back: the state at one handshake, and what happened since, to replay.

    ``ops``: a step taken (None) or a message handled (the message and its link), in order."""

    snap: Snapshot
    tick: int
    truth_len: int
    seqs: tuple[int, int]
    ops: list[tuple[Any, UdpLink] | None] = field(default_factory=list)
    served: int = 0  # handshakes speculated on since it was taken


@dataclass
class SitlStats:
    steps: int = 0
    handshakes: int = 0  # steps a companion was told something in, and answered (or timed out)
    speculated: int = 0  # speculative steps that stood
    undone: int = 0  # speculative steps undone (the answer changed the step, or speculation="undo")
    wall_s: float = 0.0  # of the stepping loop
    cpu_s: float = 0.0  # this process's CPU time in the stepping loop (the rest of the wall is waiting)
    overruns: int = 0
    max_lag_s: float = 0.0
    routed: Counter[str] = field(default_factory=Counter)


class Sitl:
    def __init__(
        self,
        islands: Islands,
        scenario: Scenario,
        configuration: str,
        *,
        seed: int = 0,
        links: dict[str, Endpoint],
        speedup: float = 1.0,
        dt_s: float = 0.05,
        lockstep_peers: tuple[str, ...] = (),
        lockstep_timeout_s: float = 10.0,
        stock_links: tuple[str, ...] = ("cas",),
        signing: Signing | None = None,
        busy_wait_s: float = 0.0,
        speculation: str = "off",
        checkpoint_every: int = CHECKPOINT_EVERY,
    ) -> None:
        self.islands = islands
        #: a handshake polls the sockets this long before it sleeps on them (a companion busy-waiting on
        #: another processor answers within it; ``uamcas run --busy-wait``)
        self.busy_wait_s = busy_wait_s
        if speculation not in SPECULATION:
            raise ValueError(f"speculation {speculation!r}: one of {', '.join(SPECULATION)}")
        self.speculation = speculation
        if checkpoint_every < 1:
            raise ValueError(f"checkpoint_every {checkpoint_every}: at least 1")
        self.checkpoint_every = checkpoint_every
        self._checkpoint: _Checkpoint | None = None
        self._replaying = False
        self.scenario = scenario
        self.dt_s = dt_s
        self.speedup = speedup  # math.inf: as fast as the CPU allows
        self.rng = np.random.default_rng(seed)
        self.ap_codec = Codec(SYSTEM, AUTOPILOT_COMPONENT)
        self.sensor_codec = Codec(SYSTEM, SENSOR_COMPONENT)
        self.signing = signing
        if signing is not None:  # wall clock: the signature's timestamps are real time (the protocol's rule)
            for codec in (self.ap_codec, self.sensor_codec):
                codec.use_signing(signing, 0, time.time())
        self.autopilot = Autopilot(islands, configuration, self.ap_codec.mav, system=SYSTEM)
        self.intruders = IntruderSet(
            intruder_specs(islands, scenario, configuration, scenario.departure_s),
            islands.intruders,
            islands.configurations[configuration].envelope.caution_m,
            rng=self.rng,
        )
        s = scenario.sensor
        self.sensor = DetectionSensor(s, self.rng)
        self._sense_every = max(1, round(1.0 / (s.rate_hz * dt_s)))
        #: each report's bytes that change only with its velocity, kept between sweeps (``adsb_rows``): a
        #: cache of a pure function of its key, so a speculative step's undo leaves it as it is
        self._adsb_tails: dict[tuple[Any, ...], bytes] = {}
        self._endpoints = links
        self._stock = set(stock_links)
        for name in links:
            self.autopilot.add_link(name, stock=name in stock_links)
        self.links: dict[str, UdpLink] = {}
        self.tick = 0
        self.truth: list[TruthSample] = []
        self.stats = SitlStats()
        unknown = set(lockstep_peers) - set(links)
        if unknown:
            raise ValueError(f"lockstep peers {sorted(unknown)} are not links ({', '.join(links)})")
        self.until_landed = False  # stop at the first touch-down after a take-off
        self.lockstep = bool(lockstep_peers)
        self.lockstep_peers = set(lockstep_peers)
        self.lockstep_timeout_s = lockstep_timeout_s
        self._awaiting: set[str] = set()
        self._pending_ts = -1
        self._selector: selectors.BaseSelector | None = None
        self._acked: asyncio.Future[bool] | None = None
        self._queued: list[tuple[Any, UdpLink]] | None = None  # received while a speculative step waits
        self._route_ahead = False  # routing past the frames a speculative step holds
        #: a lockstep companion runs as a task of this event loop (``uamcas run``'s no-CAS flight): the
        #: handshake then waits through the loop, which must run for it to answer
        self.companions_in_process = False

    @property
    def now_s(self) -> float:
        return self.tick * self.dt_s

    async def run(self, duration_s: float) -> None:
        async with AsyncExitStack() as stack:
            for name, ep in self._endpoints.items():
                codec = self.ap_codec  # decoding only; outgoing frames carry their own source ids
                self.links[name] = await stack.enter_async_context(UdpLink(ep, codec, self._on_message, name))
            start, cpu0 = time.monotonic(), time.process_time()
            end_tick = round(duration_s / self.dt_s)
            links = list(self.links.values())
            waited = self.tick
            self._selector = selectors.DefaultSelector()
            for link in links:
                self._selector.register(link.fileno(), selectors.EVENT_READ, link)
            stack.callback(self._selector.close)
            ahead: _Step | None = None
            while ahead is not None or self.tick < end_tick:
                step = ahead if ahead is not None else self._step_held(links)
                ahead = None
                for link in links:
                    link.uncork()
                if step.landed:
                    break
                if step.told:
                    self._pending_ts, self._awaiting = step.ts_ns, set(step.told)
                    if self._may_speculate(end_tick):
                        if self.tick - waited >= YIELD_EVERY_STEPS:  # before the snapshot: as between two steps
                            await asyncio.sleep(0)
                            waited = self.tick
                        ahead = self._speculate(links, end_tick)
                        self._end_handshake()
                        continue
                    await self._handshake()
                if not math.isinf(self.speedup):
                    await self._pace(start)  # in lockstep too: no faster than the speedup (to watch on a GCS)
                elif not self.lockstep_peers or self.tick - waited >= YIELD_EVERY_STEPS:
                    await asyncio.sleep(0)  # let the loop run: what arrived, other tasks
                    waited = self.tick
            self.stats.wall_s = time.monotonic() - start
            self.stats.cpu_s = time.process_time() - cpu0

    async def _pace(self, start: float) -> None:
        target = start + self.now_s / self.speedup
        lag = time.monotonic() - target
        if lag > 0:
            self.stats.overruns += lag > self.dt_s
            self.stats.max_lag_s = max(self.stats.max_lag_s, lag)
            await asyncio.sleep(0)
        else:
            await asyncio.sleep(-lag)

    def _step_held(self, links: list[UdpLink]) -> _Step:
        """One step, its frames held (corked) for the caller to send, TIMESYNC last for whom it told."""
        for link in links:
            link.cork()  # the step's frames, TIMESYNC last, go out packed at the uncork
        if self._checkpoint is not None and not self._replaying:
            self._checkpoint.ops.append(None)
        self.step()
        landed = self.until_landed and self.autopilot.vehicle.touchdown_s is not None
        if landed:
            self._record_truth()  # the touch-down itself, whatever the sensor phase
        told = [] if landed else [n for n in self.lockstep_peers if self.links[n].holding]
        ts_ns = self.tick * round(self.dt_s * 1e9)
        if told:
            data = self.ap_codec.encode(self.ap_codec.mav.timesync_encode(0, ts_ns))
            for name in told:
                self.links[name].send_bytes(data)
        return _Step(landed, told, ts_ns)

    def _may_speculate(self, end_tick: int) -> bool:
        return (
            self.speculation != "off"
            and self.tick < end_tick
            and not self.companions_in_process
            and self.signing is None  # its timestamps follow the wall clock: an undone step cannot undo them
            and math.isinf(self.speedup)
        )

    def _speculate(self, links: list[UdpLink], end_tick: int) -> _Step | None:
        """Take the steps up to the next handshake while the companions work on this one; keep them if
        their answers leave them standing (the last step taken, every frame held), else undo them (None:
        the loop takes them again)."""
        cp = self._checkpoint
        if cp is None or cp.served >= self.checkpoint_every:
            cp = self._checkpoint = self._take_checkpoint()
        cp.served += 1
        here = len(cp.ops)  # the ops up to this handshake: what an undo replays
        self._queued = []
        try:
            ahead = self._step_held(links)
            while not ahead.told and not ahead.landed and self.tick < end_tick:
                ahead = self._step_held(links)
            self._answers_on_the_sockets()
        finally:
            queued, self._queued = self._queued, None
        stands = not self._awaiting and all(_inert(m) for m, _ in queued)
        if stands and self.speculation == "on":
            self._route_ahead = True
            try:
                for msg, link in queued:
                    self._on_message(msg, link)
            finally:
                self._route_ahead = False
            self.stats.speculated += 1
            return ahead
        for link in links:
            link.discard_held()
        self._back_to(cp, here, links)
        for msg, link in queued:  # as if handled while waiting: replies go out now, before the step
            self._on_message(msg, link)
        self.stats.undone += 1
        return None

    def _take_checkpoint(self) -> _Checkpoint:
        snap = Snapshot(self.autopilot, self.intruders, self.sensor, self.stats)
        return _Checkpoint(snap, self.tick, len(self.truth), (self.ap_codec.mav.seq, self.sensor_codec.mav.seq))

    def _back_to(self, cp: _Checkpoint, here: int, links: list[UdpLink]) -> None:
        """The state at this handshake again: the checkpoint put back, then what happened since it replayed
        (the same steps, the same messages handled), every frame it sends dropped. The checkpoint is spent,
        but for ``"undo"``, which takes it again at once (the same state: it keeps serving)."""
        st = self.stats
        counted = st.handshakes, st.speculated, st.undone  # the lockstep's own, not the simulation's
        cp.snap.restore()
        self.tick = cp.tick
        del self.truth[cp.truth_len :]
        self.ap_codec.mav.seq, self.sensor_codec.mav.seq = cp.seqs
        ops = cp.ops[:here]
        if self.speculation == "undo":
            served = cp.served
            cp = self._checkpoint = self._take_checkpoint()
            cp.ops, cp.served = list(ops), served
        else:
            self._checkpoint = None
        awaiting, self._awaiting = self._awaiting, set()  # answers replayed end nothing
        self._replaying = True
        try:
            for op in ops:
                if op is None:
                    self._step_held(links)
                else:
                    for link in links:
                        link.cork()
                    self._on_message(*op)
                for link in links:
                    link.discard_held()
        finally:
            self._replaying = False
            self._awaiting = awaiting
        st.handshakes, st.speculated, st.undone = counted

    async def _handshake(self) -> None:
        """Wait for every companion told something this step to answer its TIMESYNC."""
        if self.companions_in_process:
            await self._answers_through_the_loop()
        else:
            self._answers_on_the_sockets()
        self._end_handshake()

    def _end_handshake(self) -> None:
        """Companions still silent are dropped from the lockstep (a dead one cannot hang the run)."""
        if self._awaiting:
            for name in sorted(self._awaiting):
                _log.warning(
                    "lockstep: %s silent for %.1f s at t=%.2f s, dropped from the lockstep",
                    name,
                    self.lockstep_timeout_s,
                    self.now_s,
                )
                self.stats.routed[f"lockstep_dropped_{name}"] += 1
            self.lockstep_peers -= self._awaiting
            self._checkpoint = None  # the steps since it told a companion that is gone: no replay of them
        self.stats.handshakes += 1

    def _answers_on_the_sockets(self) -> None:
        """Waited on the links' sockets directly, not through the event loop: a loop iteration, a future
        and a timer per step cost about as much as the ping-pong itself (~45 us of ~100 us, measured
        between two processes here). What arrives meanwhile, on any link, is handled as the loop would
        handle it; the loop itself runs every ``YIELD_EVERY_STEPS`` steps. With ``busy_wait_s`` the
        sockets are polled, not slept on, for that long first."""
        assert self._selector is not None
        now = time.monotonic()
        end, poll_until = now + self.lockstep_timeout_s, now + self.busy_wait_s
        while self._awaiting and now < poll_until:  # busy-waiting: each socket read in turn, no select
            for link in self.links.values():
                link.read_ready()
            now = time.monotonic()
        while self._awaiting:
            now = time.monotonic()
            if now >= end:
                return
            for key, _ in self._selector.select(end - now):
                key.data.read_ready()

    async def _answers_through_the_loop(self) -> None:
        """A companion that is a task of this process's event loop answers only while the loop runs."""
        loop = asyncio.get_running_loop()
        self._acked = acked = loop.create_future()
        timer = loop.call_later(self.lockstep_timeout_s, lambda: acked.done() or acked.set_result(False))
        await acked
        timer.cancel()
        self._acked = None

    def truth_rows(self) -> list[dict[str, Any]]:
        """Ground truth, one row per sensor step, as ``write_truth`` writes it and the metrics read it
        (never the tracks): the intruders as an (n, 3) array."""
        return [{"t_s": round(s.t_s, 6), "own": list(s.own), "intruders": s.intruders, "landed": s.landed}
                for s in self.truth]  # fmt: skip

    def write_truth(self, path: Path) -> None:
        """Ground truth, one JSON line per sensor step."""
        with path.open("w") as fh:
            for row in self.truth_rows():
                fh.write(json.dumps({**row, "intruders": row["intruders"].tolist()}) + "\n")

    def step(self) -> None:
        """One physics step and everything due in it."""
        ap = self.autopilot
        ap.step(self.dt_s)
        self.tick += 1
        t = self.now_s
        own = ap.vehicle.own_state()
        self.intruders.step(t - self.dt_s, self.dt_s, own.position(), own.velocity())
        if self.tick % self._sense_every == 0:
            batch = self.sensor.sweep(t, self.intruders, own.position())
            adsb = mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE
            to = [n for n in self.links if n not in self._stock or ap.wants(n, adsb)]
            if len(batch):
                # one batch of frames, packed into as few datagrams as an MTU allows, for every link
                blob, ends = self._adsb(batch)
                packed = list(datagrams(blob, ends))
                for name in to:
                    for data in packed:
                        self.links[name].send_bytes(data)
            self._record_truth()
        if self.tick % round(1.0 / self.dt_s) == 0:
            if self.signing is not None:
                for codec in (self.ap_codec, self.sensor_codec):
                    codec.tick(timestamp_of(time.time()))
            hb = self.sensor_codec.mav.heartbeat_encode(
                mavlink.MAV_TYPE_ADSB, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
            )
            self._broadcast([hb], self.sensor_codec)
        self._telemetry(t)
        self._broadcast(ap.mission.tick(t), self.ap_codec)
        self.stats.steps += 1

    def _adsb(self, batch: Any) -> tuple[bytes, Any]:
        """The sweep's ADSB_VEHICLE frames and where each ends: as one batch, or one by one when signed."""
        frame = self.islands.geography.frame
        if not self.sensor_codec.signing:
            return adsb_frames(batch, frame, self.sensor_codec.mav, self._adsb_tails)
        frames = [self.sensor_codec.encode(m) for m in adsb_messages(batch, frame, self.sensor_codec.mav)]
        return b"".join(frames), np.cumsum([len(f) for f in frames])

    def _telemetry(self, t: float) -> None:
        """Each link's due streams; a message due on several links is built and encoded once."""
        ap = self.autopilot
        encoded: dict[int, bytes | None] = {}
        for name, link in self.links.items():
            for msg_id in ap.due(t, name):
                if msg_id not in encoded:
                    args = ap.build_args(msg_id)
                    if args is not None:
                        encoded[msg_id] = self.ap_codec.encode_args(STREAM_CLASSES[msg_id], args)
                    else:
                        msg = ap.build(msg_id)
                        encoded[msg_id] = None if msg is None else self.ap_codec.encode(msg)
                data = encoded[msg_id]
                if data is not None:
                    link.send_bytes(data)

    def _timesync(self, msg: Any, link: UdpLink) -> None:
        if msg.tc1 == 0:  # a request: answer it, as an autopilot does
            link.send_bytes(
                self.ap_codec.encode(self.ap_codec.mav.timesync_encode(self.tick * round(self.dt_s * 1e9), msg.ts1))
            )
        else:
            self._answered(msg, link)

    def _answered(self, msg: Any, link: UdpLink) -> None:
        if msg.ts1 == self._pending_ts and link.name in self._awaiting:
            self._awaiting.discard(link.name)
            if not self._awaiting and self._acked is not None and not self._acked.done():
                self._acked.set_result(True)

    def _record_truth(self) -> None:
        own = self.autopilot.vehicle.s
        self.truth.append(
            TruthSample(
                self.now_s,
                (own.x_m, own.y_m, own.z_m),
                self.intruders.pos.copy(),  # a copy, not 1,000 tuples a sweep: turned into lists when written
                self.autopilot.landed,
            )
        )

    def _broadcast(self, msgs: list[Any], codec: Codec) -> None:
        self._send_to(msgs, codec, list(self.links))

    def _send_to(self, msgs: list[Any], codec: Codec, names: list[str]) -> None:
        for m in msgs:
            data = codec.encode(m)
            for name in names:
                self.links[name].send_bytes(data)

    def _on_message(self, msg: Any, link: UdpLink) -> None:
        if self._queued is not None:  # a speculative step waits on the answer: judged once it is in
            self._queued.append((msg, link))
            if msg.get_type() == "TIMESYNC" and msg.tc1 != 0:
                self._answered(msg, link)
            return
        if self._checkpoint is not None and not self._replaying:
            self._checkpoint.ops.append((msg, link))
        if msg.get_type() == "TIMESYNC":
            self._timesync(msg, link)
            return
        target_sys = getattr(msg, "target_system", 0)
        target_comp = getattr(msg, "target_component", 0)
        for_us = target_sys in (0, SYSTEM) and target_comp in (0, AUTOPILOT_COMPONENT)
        if for_us:
            for reply in self.autopilot.handle(msg, self.now_s, link.name):
                link.send_bytes(self.ap_codec.encode(reply))
        if target_sys == SYSTEM and target_comp == AUTOPILOT_COMPONENT:
            return  # addressed to the autopilot alone: consumed
        if not for_us:
            self.stats.routed["not_for_us"] += 1
        raw = bytes(msg.get_msgbuf())
        for name, other in self.links.items():
            if other is not link:
                (other.send_ahead if self._route_ahead else other.send_bytes)(raw)
                self.stats.routed[f"{link.name}->{name}"] += 1


def _inert(msg: Any) -> bool:
    """Handled, it changes no step: a TIMESYNC answer only ends a handshake; what the autopilot does not
    act on (HEARTBEAT, STATUSTEXT, COLLISION, ...) is only counted and routed."""
    t = msg.get_type()
    return msg.tc1 != 0 if t == "TIMESYNC" else not acts_on(t)


def log_summary(sitl: Sitl) -> None:
    """The run's counters, in the log: steps, handshakes and speed, links, autopilot, routing."""
    st = sitl.stats
    _log.info(
        "stopped at t=%.1f s after %d steps (%d handshakes, %.0fx real time, %.2f CPU s of %.2f wall s), %d overruns",
        sitl.now_s,
        st.steps,
        st.handshakes,
        sitl.now_s / st.wall_s if st.wall_s > 0 else math.inf,
        st.cpu_s,
        st.wall_s,
        st.overruns,
    )
    if st.speculated or st.undone:
        _log.info("speculative steps: %d stood, %d undone", st.speculated, st.undone)
    _log.info("decode errors: %s", dict(sitl.ap_codec.errors))
    for name, link in sitl.links.items():
        _log.info("link %s: %s", name, dict(link.stats))
    _log.info("autopilot: %s; mission: %s", dict(sitl.autopilot.stats), dict(sitl.autopilot.mission.stats))
    _log.info("routing: %s", dict(sitl.stats.routed))
