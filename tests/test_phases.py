"""The phase table: complete, enforced, and obeyed by the engine under random track histories."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, event, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from tests.harness import ungated
from uamcas_mav.core.airborne import AirborneEngine
from uamcas_mav.core.inputs import OwnState, TrackBatch
from uamcas_mav.core.phases import RANK, TRANSITIONS, Phase, check_transition, is_escalation
from uamcas_mav.errors import IllegalTransition
from uamcas_mav.islands import load_islands

ISLANDS = ungated(load_islands())  # `place` re-places an id anywhere at once: the phase machine, not the gates
CONFIG = "vectored_thrust"


def test_table_is_complete_and_closed() -> None:
    assert set(TRANSITIONS) == set(Phase)
    assert set(RANK) == set(Phase)
    for source, targets in TRANSITIONS.items():
        assert source not in targets
        assert targets <= set(Phase)
    # Every phase can be reached, and every phase can be left.
    reachable = set().union(*TRANSITIONS.values())
    assert reachable == set(Phase)
    # Collision is reachable from every phase: escalation to it is never blocked.
    assert all(Phase.COLLISION in TRANSITIONS[p] for p in Phase if p is not Phase.COLLISION)


def test_illegal_transition_raises() -> None:
    with pytest.raises(IllegalTransition, match="clear -> diverting"):
        check_transition(Phase.CLEAR, Phase.DIVERTING)
    with pytest.raises(IllegalTransition):
        check_transition(Phase.EMERGENCY, Phase.CLEAR)  # de-escalation from emergency is only by diversion
    assert is_escalation(Phase.TACTICAL, Phase.EMERGENCY) and not is_escalation(Phase.TACTICAL, Phase.RECOVERING)


class EngineMachine(RuleBasedStateMachine):
    """Random track histories against the engine; an oracle recomputes the envelopes from truth."""

    @initialize()
    def start(self) -> None:
        self.engine = AirborneEngine(ISLANDS, CONFIG)
        self.cfg = ISLANDS.configurations[CONFIG]
        self.params = ISLANDS.manoeuvres.airborne
        self.t = 0.0
        self.speed = self.cfg.cruise_m_s
        self.tracks: dict[int, tuple[np.ndarray, np.ndarray, int]] = {}  # id -> (pos at t, vel, class)
        self.dropped: dict[int, tuple[np.ndarray, np.ndarray, float]] = {}  # id -> (pos, vel, last update)
        self.history: list[tuple[float, int, bool]] = []  # (t, max level, a caution track closing)
        self.last = None
        self.own_valid = True

    def own_pos(self) -> np.ndarray:
        return np.array([0.0, self.speed * self.t, 304.8])

    @rule(
        tid=st.integers(1, 3),
        rng=st.one_of(st.floats(1600, 3500), st.floats(0, 4000)),
        bearing=st.floats(-0.5, 0.5) | st.floats(-math.pi, math.pi),
        dz=st.floats(-200, 200),
        speed=st.floats(0, 25),
        course=st.floats(0, 2 * math.pi),
        cls=st.sampled_from([0, 1, 2]),
    )
    def place(self, tid, rng, bearing, dz, speed, course, cls) -> None:
        pos = self.own_pos() + np.array([rng * math.sin(bearing), rng * math.cos(bearing), dz])
        vel = np.array([speed * math.sin(course), speed * math.cos(course), 0.0])
        self.tracks[tid] = (pos, vel, cls)
        self.dropped.pop(tid, None)
        self.step(0.1)

    @rule(tid=st.integers(1, 3))
    def drop(self, tid) -> None:
        if tid in self.tracks:
            pos, vel, _ = self.tracks.pop(tid)
            self.dropped[tid] = (pos, vel, self.t)  # the engine coasts it until the maximum track age
        self.step(0.1)

    @rule(dt=st.sampled_from([0.1, 0.5, 1.0, 2.0, 5.0]), n=st.integers(1, 20))
    def advance(self, dt, n) -> None:
        for _ in range(n):
            self.step(dt)

    @rule()
    def lose_own_state(self) -> None:
        self.own_valid = False
        self.step(0.1)
        assert self.last.health == "degraded" and not self.last.clear
        self.own_valid = True

    def step(self, dt: float) -> None:
        self.t = round(self.t + dt, 6)
        for tid, (pos, vel, cls) in list(self.tracks.items()):
            self.tracks[tid] = (pos + vel * dt, vel, cls)
        ids = sorted(self.tracks)
        p = [self.tracks[i][0] for i in ids]
        v = [self.tracks[i][1] for i in ids]
        batch = TrackBatch.of(
            ids,
            self.t,
            [q[0] for q in p],
            [q[1] for q in p],
            [q[2] for q in p],
            [math.hypot(w[0], w[1]) for w in v],
            [math.atan2(w[0], w[1]) % (2 * math.pi) for w in v],
            [w[2] for w in v],
            [self.tracks[i][2] for i in ids],
        )
        o = self.own_pos()
        own = OwnState(self.t, o[0], o[1] if self.own_valid else math.nan, o[2], 0.0, self.speed, 0.0, 0.0)
        before = self.engine.phase
        self.last = self.engine.step(self.t, own, batch)
        for ch in self.last.phase_changes:
            assert ch.target in TRANSITIONS[ch.source]
            event(f"{ch.source.value} -> {ch.target.value}")
        if not self.own_valid:
            assert self.last.phase is before  # degraded: no decision on bad own state
            return
        env = self.cfg.envelope
        max_age = ISLANDS.intruders.tracking.max_track_age_s
        coasting = {
            i: (p0 + v0 * (self.t - t0), v0) for i, (p0, v0, t0) in self.dropped.items() if self.t - t0 <= max_age
        }
        known = {i: (self.tracks[i][0], self.tracks[i][1]) for i in ids} | coasting
        level, closing = 0, False
        for pos, vel in known.values():
            rel = pos - o
            h, vz = math.hypot(rel[0], rel[1]), abs(rel[2])
            lv = int(env.levels(np.array([h]), np.array([vz]))[0])
            level = max(level, lv)
            relv = vel - np.array([0.0, self.speed, 0.0])
            if (
                lv >= 1
                and float(np.dot(rel, relv)) / max(np.linalg.norm(rel), 1e-9) <= self.params.closing_tolerance_m_s
            ):
                closing = True
        self.history.append((self.t, level, closing))
        changes = {(c.source, c.target): c.t_s for c in self.last.phase_changes}
        # Escalation is immediate.
        if level == 3:
            assert self.last.phase is Phase.COLLISION
        elif level == 2:
            assert self.last.phase is Phase.EMERGENCY
        # De-escalation only after the hold time.
        if (Phase.TACTICAL, Phase.RECOVERING) in changes:
            window = [h for h in self.history if h[0] > self.t - self.params.clear_hold_s]
            assert not any(c for _, _, c in window), "left tactical while a track was closing inside caution"
        if (Phase.EMERGENCY, Phase.DIVERTING) in changes:
            window = [h for h in self.history if h[0] > self.t - self.params.health_check_s]
            assert all(lv < 2 for _, lv, _ in window), "diverted while a track was inside warning"

    @invariant()
    def clear_means_clear(self) -> None:
        if self.last is not None and self.last.clear:
            assert self.history and self.history[-1][1] < 2


EngineMachine.TestCase.settings = settings(
    max_examples=100, stateful_step_count=40, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
test_engine_phase_machine = EngineMachine.TestCase
