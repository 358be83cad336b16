"""Intruders as a struct of arrays: ground truth only (the CAS sees them through ``sensor``).

Behaviours (SPEC Island 3; parameters in the intruder island, ``[unpredictable]`` and ``[birds]``;
docs/scenarios.md, "Intruder behaviours"):
- ``predictable``: keeps its planned straight trajectory.
- ``unpredictable``: flies its plan until it is inside the ownship's caution envelope (times
  ``pursue_caution_factor``) — when the tactical manoeuvre starts, so that manoeuvre is chosen on
  the planned geometry — then pursues it whatever the ownship does: each step it takes the heading
  that brings it closest to an ownship keeping its velocity (within ``lead_limit_s``; the quickest
  intercept where it is fast enough, otherwise the best miss), at its own speed (at least its
  class's typical one, at most its top speed), its velocity changing by at most
  ``accel_m_s2`` per second, matching the ownship's altitude at its class's climb and dive rates.
  It gives up after ``persistence_s`` of pursuit, or once the ownship is farther than
  ``give_up_range_m`` and opening, and then flies straight on, level, at its typical speed. So a
  drone (25 m/s at most) cannot catch an eVTOL that flies away at 30-78 m/s, but it can follow one
  that hovers or descends.
- ``erratic`` (birds; SPEC row 14, the bird the system fails against): pursues as an unpredictable
  intruder does and, whenever it is above the ownship, stoops on it — in the dive its speed limit
  is the class's ``stoop_m_s`` (a raptor's stoop, far above its level speed) and gravity adds to
  what it can change its velocity by. A bird above an eVTOL that descends to hover, or turns
  towards it, can then reach it.
- ``trajectory``: a CSV trajectory (``sim_vehicles.trajectory``), interpolated in time.
- Birds not in pursuit react once when the ownship comes within the reaction range: dive, climb or
  no reaction, drawn from the injected generator with the strike-report shares of the island.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim_vehicles.trajectory import Trajectory
from uamcas_mav.islands.configurations import G_M_S2
from uamcas_mav.islands.intruders import Intruders

PREDICTABLE, UNPREDICTABLE, TRAJECTORY, ERRATIC = 0, 1, 2, 3
BEHAVIOURS = {"predictable": PREDICTABLE, "unpredictable": UNPREDICTABLE, "erratic": ERRATIC}
BIRD_CODE = 2
STOOP_ABOVE_M = 10.0  # an erratic bird stoops on a target at least this far below it


@dataclass
class IntruderSpec:
    track_id: int
    class_code: int
    behaviour: int
    appear_s: float
    position_m: tuple[float, float, float]  # at appear_s
    velocity_m_s: tuple[float, float, float]
    trajectory: Trajectory | None = None  # set for behaviour TRAJECTORY


class IntruderSet:
    def __init__(
        self,
        specs: list[IntruderSpec],
        model: Intruders,
        caution_m: float,
        rng: np.random.Generator | None = None,
    ) -> None:
        """``caution_m``: the ownship's caution radius (an unpredictable intruder pursues from inside it)."""
        self.pursue_range_m = model.pursuit.pursue_caution_factor * caution_m
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.pursuit = model.pursuit
        self.birds = model.birds
        self.trajectories = {i: s.trajectory for i, s in enumerate(specs) if s.trajectory is not None}
        self.reacted = np.zeros(len(specs), bool)
        n = len(specs)
        by_code = model.by_code()
        classes = [by_code[s.class_code] for s in specs]
        self.track_id = np.array([s.track_id for s in specs], np.int64)
        self.class_code = np.array([s.class_code for s in specs], np.int64)
        self.behaviour = np.array([s.behaviour for s in specs], np.int64)
        self.appear_s = np.array([s.appear_s for s in specs], float)
        self.pos = np.array([s.position_m for s in specs], float).reshape(n, 3)
        self.vel = np.array([s.velocity_m_s for s in specs], float).reshape(n, 3)
        self.max_speed = np.array([c.max_speed_m_s for c in classes], float)
        self.typical_speed = np.array([c.typical_speed_m_s for c in classes], float)
        # a pursuer keeps its own speed (at least its class's typical one, at most its top speed)
        planned = np.linalg.norm(self.vel[:, :2], axis=1)
        self.chase_speed = np.minimum(np.maximum(planned, self.typical_speed), self.max_speed)
        self.accel = np.array([c.accel_m_s2 for c in classes], float)
        self.climb = np.array([c.climb_m_s for c in classes], float)
        self.dive = np.array([c.dive_m_s for c in classes], float)
        self.stoop = np.array([c.stoop_m_s for c in classes], float)
        self.pursuing = np.zeros(n, bool)
        self.done = np.zeros(n, bool)  # gave up: straight on from then
        self._birds_left = int((self.class_code == BIRD_CODE).sum())  # birds that may still react
        self.pursuit_start_s = np.full(n, np.nan)
        self.vel_version = 0  # changes whenever a velocity may have (what a sensor may cache on)
        self._pursuers = 0  # pursuing and not given up
        self._top_speed = np.zeros(n)  # the fastest each can close in without pursuing (per vel_version)
        self._top_speed_key = -1
        self._chasers_left = int(((self.behaviour == UNPREDICTABLE) | (self.behaviour == ERRATIC)).sum())
        self.all_in_s = float(self.appear_s.max()) if n else -np.inf  # every intruder has appeared from then
        # The fastest each can ever fly, whatever it does (a pursuit, a stoop, a bird's reaction): what
        # bounds how soon it can come near. A CSV path's speeds are its own: unbounded here.
        v0 = np.linalg.norm(self.vel, axis=1)
        reaction = np.full(n, max(self.birds.dive_m_s, self.birds.climb_m_s))
        vertical = np.maximum.reduce([self.climb, self.dive, reaction])
        self.speed_bound = np.maximum.reduce([v0, np.hypot(np.maximum(self.max_speed, v0), vertical), self.stoop])
        for i in self.trajectories:
            self.speed_bound[i] = np.inf
        for constant in (self.track_id, self.class_code, self.behaviour, self.max_speed, self.typical_speed,
                         self.chase_speed, self.accel, self.climb, self.dive, self.stoop):  # fmt: skip
            constant.flags.writeable = False  # what the flight never changes (a lockstep snapshot keeps it)

    def place(self, i: int, t_s: float, pos: NDArray[np.float64], vel: NDArray[np.float64]) -> None:
        """Intruder ``i`` appears now, here, at this velocity (an encounter placed as the flight goes)."""
        self.appear_s[i], self.pos[i], self.vel[i] = t_s, pos, vel
        self.all_in_s = float(self.appear_s.max())
        self.speed_bound[i] = max(self.speed_bound[i], float(np.linalg.norm(vel)))
        self.vel_version += 1

    def active(self, t_s: float) -> NDArray[np.bool_]:
        return self.appear_s <= t_s

    def relative(
        self, t_s: float, own_pos: NDArray[np.float64], own_vel: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None:
        """Positions and velocities of the intruders in the sky relative to the ownship, with their
        ``speed_bound``; None if none is in the sky."""
        if t_s >= self.all_in_s:
            return (self.pos - own_pos, self.vel - own_vel, self.speed_bound) if self.track_id.shape[0] else None
        active = self.active(t_s)
        if not active.any():
            return None
        return self.pos[active] - own_pos, self.vel[active] - own_vel, self.speed_bound[active]

    def steps_out_of_reach(self, t_s: float, dt_s: float, own_pos: NDArray[np.float64], own_speed_m_s: float,
                           reach_m: float, range_m: float | None = None) -> int:  # fmt: skip
        """Whole steps for which no intruder can come within ``reach_m`` of the ownship nor change how it
        flies (every active one flies a straight line: not pursuing, no CSV path) and none appears:
        the steps a caller may fly at once. With ``range_m`` (a sensor's range, beyond ``reach_m``),
        an intruder within it must also stay within it, and one beyond it beyond it: the sensor then
        sees the same intruders all along. 0 when that cannot be promised."""
        if not self.track_id.shape[0]:
            return 10**9  # an empty sky
        if self._pursuers or (self.trajectories and t_s >= self.appear_s.min()):
            return 0  # not every intruder in the sky flies a straight line
        if self._top_speed_key != self.vel_version:
            self._top_speed = np.maximum(np.linalg.norm(self.vel, axis=1), self.max_speed)
            self._top_speed_key = self.vel_version
        steps = np.inf
        if t_s >= self.all_in_s:  # the common case: every intruder in the sky, no masks
            pos, top = self.pos, self._top_speed
        else:
            active = self.active(t_s)
            steps = self._steps_to_appear(t_s, dt_s, active)
            if not active.any():
                return int(max(0, min(steps, 1e9)))
            pos, top = self.pos[active], self._top_speed[active]
        d = np.linalg.norm(pos - own_pos, axis=1)
        gap = d - reach_m
        if range_m is not None:
            gap = np.where(d <= range_m, np.minimum(gap, range_m - d), d - range_m)
        gap -= 10.0 * dt_s * own_speed_m_s
        steps = min(steps, float(np.floor((gap / ((own_speed_m_s + top) * dt_s)).min())))
        return int(max(0, steps))

    def steps_beyond(self, t_s: float, dt_s: float, own_pos: NDArray[np.float64], own_speed_m_s: float,
                     reach_m: float) -> int:  # fmt: skip
        """Whole steps for which no intruder, appeared or appearing, can come within ``reach_m`` of the
        ownship, at the fastest it can fly (``speed_bound``) whatever it does: a bound on distance only."""
        active = self.active(t_s)
        steps = self._steps_to_appear(t_s, dt_s, active) if t_s < self.all_in_s else np.inf
        if active.any():
            d = np.linalg.norm(self.pos[active] - own_pos, axis=1) - reach_m
            steps = min(steps, float(np.floor((d / ((own_speed_m_s + self.speed_bound[active]) * dt_s)).min())))
        return int(max(0, min(steps, 1e9)))

    def _steps_to_appear(self, t_s: float, dt_s: float, active: NDArray[np.bool_]) -> float:
        """Whole steps before the next intruder appears (some has not yet)."""
        return float(np.floor((self.appear_s[~active].min() - t_s) / dt_s) - 1)

    def step(self, t_s: float, dt_s: float, own_pos: NDArray[np.float64], own_vel: NDArray[np.float64]) -> None:
        """Advance from ``t_s`` to ``t_s + dt_s``; an intruder appearing inside the step moves only from then."""
        if self.track_id.shape[0] == 0:
            return
        if t_s >= self.all_in_s and not (self._chasers_left or self._birds_left or self.trajectories):
            self.pos += self.vel * dt_s  # every one in the sky, on a straight line: what the general path gives
            return
        self.vel_version += 1  # velocities may change below (pursuit, reactions, a CSV path)
        active = self.active(t_s)
        if not self.trajectories and not (self.appear_s <= t_s + dt_s).any():
            return  # none has appeared, none appears within the step
        unpred = active & ((self.behaviour == UNPREDICTABLE) | (self.behaviour == ERRATIC)) & ~self.done
        if unpred.any():
            self._pursue(t_s, dt_s, unpred, own_pos, own_vel)
        self._bird_reactions(active & ~self.pursuing, own_pos)
        flown = np.clip(t_s + dt_s - self.appear_s, 0.0, dt_s)
        self.pos += self.vel * flown[:, None]
        for i, traj in self.trajectories.items():  # CSV intruders: a few, interpolated, not integrated
            self.pos[i], self.vel[i] = traj.at(t_s + dt_s)

    def _pursue(
        self,
        t_s: float,
        dt_s: float,
        unpred: NDArray[np.bool_],
        own_pos: NDArray[np.float64],
        own_vel: NDArray[np.float64],
    ) -> None:
        p = self.pursuit
        rel = own_pos - self.pos
        start = unpred & ~self.pursuing & (np.linalg.norm(rel, axis=1) <= self.pursue_range_m)
        self.pursuing |= start
        self._pursuers += int(start.sum())
        self.pursuit_start_s[start] = t_s
        chase = unpred & self.pursuing
        if not chase.any():
            return
        opening = np.einsum("ij,ij->i", rel, own_vel - self.vel) > 0
        quit = chase & (
            (t_s - self.pursuit_start_s >= p.persistence_s)
            | ((np.linalg.norm(rel, axis=1) > p.give_up_range_m) & opening)
        )
        if quit.any():  # straight on, level, at its typical speed, the way it was heading
            h = np.maximum(np.hypot(self.vel[quit, 0], self.vel[quit, 1]), 1e-9)
            self.vel[quit, :2] *= (self.typical_speed[quit] / h)[:, None]
            self.vel[quit, 2] = 0.0
            self.done |= quit
            self._chasers_left -= int(quit.sum())
            self._pursuers -= int(quit.sum())
            chase &= ~quit
        idx = np.flatnonzero(chase)
        if idx.size == 0:
            return
        r = rel[idx]
        stooping = (self.behaviour[idx] == ERRATIC) & (r[:, 2] < -STOOP_ABOVE_M) & (self.stoop[idx] > 0)
        s = np.where(stooping, self.stoop[idx], self.chase_speed[idx])
        heading = _seek_heading(r[:, :2], own_vel[:2], self.vel[idx, :2], s, p.lead_limit_s)
        want_h = np.column_stack([np.sin(heading), np.cos(heading)]) * s[:, None]
        t_v = np.maximum(np.linalg.norm(r, axis=1) / s, 1.0)
        dive = np.where(stooping, self.stoop[idx], self.dive[idx])
        want_z = np.clip((r[:, 2] + own_vel[2] * t_v) / t_v, -dive, self.climb[idx])
        want = np.column_stack([want_h, want_z])
        total = np.linalg.norm(want, axis=1)  # a stoop is limited in speed, not per axis
        want[stooping] *= np.minimum(1.0, s[stooping] / np.maximum(total[stooping], 1e-9))[:, None]
        dv = want - self.vel[idx]
        mag = np.linalg.norm(dv, axis=1)
        limit = np.where(stooping, np.maximum(self.accel[idx], G_M_S2), self.accel[idx]) * dt_s
        scale = np.where(mag > limit, limit / np.maximum(mag, 1e-12), 1.0)
        self.vel[idx] += dv * scale[:, None]

    def _bird_reactions(self, active: NDArray[np.bool_], own_pos: NDArray[np.float64]) -> None:
        if not self._birds_left:
            return
        near = active & (self.class_code == BIRD_CODE) & ~self.reacted
        if not near.any():
            return
        near &= np.linalg.norm(self.pos - own_pos, axis=1) <= self.birds.range_m
        for i in np.flatnonzero(near):  # once per bird, seeded: the same seed gives the same reactions
            self.reacted[i] = True
            self._birds_left -= 1
            u = self.rng.random()
            if u < self.birds.dive_p:
                self.vel[i, 2] = -self.birds.dive_m_s
            elif u < self.birds.dive_p + self.birds.climb_p:
                self.vel[i, 2] = self.birds.climb_m_s


#: candidate headings of a pursuer, relative to its own (every 10 deg)
_CANDIDATES_RAD = np.radians(np.arange(-180.0, 180.0, 10.0))


def _seek_heading(
    rel_xy: NDArray[np.float64],
    own_vel_xy: NDArray[np.float64],
    vel_xy: NDArray[np.float64],
    speed: NDArray[np.float64],
    limit_s: float,
) -> NDArray[np.float64]:
    """The heading (rad from north) that brings each pursuer closest to an ownship keeping its
    velocity, within ``limit_s`` — and soonest among equally close ones: an intercept where the
    pursuer is fast enough, otherwise the best miss it can make (the mirror image of avoidance).
    ``rel_xy`` is from the pursuer to the ownship."""
    own_heading = np.arctan2(vel_xy[:, 0], vel_xy[:, 1])
    h = own_heading[:, None] + _CANDIDATES_RAD[None, :]  # (n, k)
    ux, uy = np.sin(h) * speed[:, None], np.cos(h) * speed[:, None]
    wx, wy = own_vel_xy[0] - ux, own_vel_xy[1] - uy  # the ownship's velocity relative to the pursuer
    rx, ry = rel_xy[:, 0:1], rel_xy[:, 1:2]
    w2 = np.maximum(wx**2 + wy**2, 1e-12)
    t = np.clip(-(rx * wx + ry * wy) / w2, 0.0, limit_s)
    miss = np.hypot(rx + wx * t, ry + wy * t)
    score = miss + t  # one metre of miss weighs as one second: among intercepts, the quickest
    return h[np.arange(h.shape[0]), np.argmin(score, axis=1)]
