"""Intruders as a struct of arrays: ground truth only (the CAS sees them through ``sensor``).

Behaviours (SPEC Island 3):
- ``predictable``: keeps its planned straight trajectory.
- ``unpredictable``: flies its plan until the ownship manoeuvres (its velocity departs from the
  one it had when the intruder first saw it by more than ``react_m_s``), then keeps closing on
  the ownship along the line of sight at the closing speed it had, until it is within
  ``stop_m``; after that it flies straight on. A deliberately adversarial model: the tactical
  manoeuvre alone does not resolve the conflict, so the emergency branch is reached.
- ``trajectory``: a CSV trajectory (``sim_vehicles.trajectory``), interpolated in time.
- Birds, whatever their behaviour, may react once when the ownship comes within the reaction
  range: dive, climb or no reaction, drawn from the injected generator with the strike-report
  shares of Island 3 (dive 27 %, climb 17 %, the rest no reaction).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim_vehicles.trajectory import Trajectory

PREDICTABLE, UNPREDICTABLE, TRAJECTORY = 0, 1, 2
BEHAVIOURS = {"predictable": PREDICTABLE, "unpredictable": UNPREDICTABLE}
BIRD_CODE = 2


@dataclass
class IntruderSpec:
    track_id: int
    class_code: int
    behaviour: int
    appear_s: float
    position_m: tuple[float, float, float]  # at appear_s
    velocity_m_s: tuple[float, float, float]
    stop_m: float = 0.0  # unpredictable: stop closing inside this range
    trajectory: Trajectory | None = None  # set for behaviour TRAJECTORY


@dataclass(frozen=True)
class BirdReaction:
    """Island 3 (bird strike reports): shares of dive / climb, and how hard."""

    range_m: float = 600.0
    dive_p: float = 0.27
    climb_p: float = 0.17
    dive_m_s: float = 6.0
    climb_m_s: float = 3.0


class IntruderSet:
    def __init__(
        self,
        specs: list[IntruderSpec],
        react_m_s: float = 2.0,
        rng: np.random.Generator | None = None,
        birds: BirdReaction | None = None,
    ) -> None:
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.birds = birds if birds is not None else BirdReaction()
        self.trajectories = {i: s.trajectory for i, s in enumerate(specs) if s.trajectory is not None}
        self.reacted = np.zeros(len(specs), bool)
        n = len(specs)
        self.track_id = np.array([s.track_id for s in specs], np.int64)
        self.class_code = np.array([s.class_code for s in specs], np.int64)
        self.behaviour = np.array([s.behaviour for s in specs], np.int64)
        self.appear_s = np.array([s.appear_s for s in specs], float)
        self.pos = np.array([s.position_m for s in specs], float).reshape(n, 3)
        self.vel = np.array([s.velocity_m_s for s in specs], float).reshape(n, 3)
        self.stop_m = np.array([s.stop_m for s in specs], float)
        self.react_m_s = react_m_s
        self.pursuing = np.zeros(n, bool)
        self.done = np.zeros(n, bool)
        self.closing_m_s = np.zeros(n)
        self._own_ref: NDArray[np.float64] | None = None

    def active(self, t_s: float) -> NDArray[np.bool_]:
        return self.appear_s <= t_s

    def step(self, t_s: float, dt_s: float, own_pos: NDArray[np.float64], own_vel: NDArray[np.float64]) -> None:
        """Advance from ``t_s`` to ``t_s + dt_s``; an intruder appearing inside the step moves only from then."""
        if self.track_id.shape[0] == 0:
            return
        active = self.active(t_s)
        unpred = active & (self.behaviour == UNPREDICTABLE) & ~self.done
        if unpred.any():
            if self._own_ref is None:
                self._own_ref = own_vel.copy()
            rel = own_pos - self.pos
            rng = np.maximum(np.linalg.norm(rel, axis=1), 1e-9)
            los = rel / rng[:, None]
            start = unpred & ~self.pursuing & (np.linalg.norm(own_vel - self._own_ref) > self.react_m_s)
            if start.any():
                # Closing speed it had when the ownship manoeuvred: kept from now on.
                self.closing_m_s[start] = np.maximum(np.einsum("ij,ij->i", self.vel[start] - own_vel, los[start]), 5.0)
                self.pursuing |= start
            chase = unpred & self.pursuing
            self.done |= chase & (rng <= self.stop_m)
            chase &= ~self.done
            self.vel[chase] = own_vel + los[chase] * self.closing_m_s[chase, None]
        self._bird_reactions(active, own_pos)
        flown = np.clip(t_s + dt_s - self.appear_s, 0.0, dt_s)
        self.pos += self.vel * flown[:, None]
        for i, traj in self.trajectories.items():  # CSV intruders: a few, interpolated, not integrated
            self.pos[i], self.vel[i] = traj.at(t_s + dt_s)

    def _bird_reactions(self, active: NDArray[np.bool_], own_pos: NDArray[np.float64]) -> None:
        near = active & (self.class_code == BIRD_CODE) & ~self.reacted
        if not near.any():
            return
        near &= np.linalg.norm(self.pos - own_pos, axis=1) <= self.birds.range_m
        for i in np.flatnonzero(near):  # once per bird, seeded: the same seed gives the same reactions
            self.reacted[i] = True
            u = self.rng.random()
            if u < self.birds.dive_p:
                self.vel[i, 2] = -self.birds.dive_m_s
            elif u < self.birds.dive_p + self.birds.climb_p:
                self.vel[i, 2] = self.birds.climb_m_s
