"""The live track table: a struct of numpy arrays sorted by track id, updated without Python loops.

Bad updates are dropped and counted by reason, never raised: they come from the sensor, not
from the caller. Reasons: ``nonfinite`` (NaN/inf), ``negative_speed``, ``implausible`` (speed
or climb beyond the Island 3 gates), ``unknown_class``, ``future`` (observed after ``now``),
``stale`` (older than the maximum track age on arrival), ``duplicate`` (same id twice in one
batch: the newest observation is kept), ``out_of_order`` (not newer than what the table has);
``expired`` counts tracks removed for not being updated within the maximum age.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
from numpy.typing import NDArray

from uamcas_mav.core.inputs import TrackBatch
from uamcas_mav.islands.intruders import Intruders

DROP_REASONS = (
    "nonfinite",
    "negative_speed",
    "implausible",
    "unknown_class",
    "future",
    "stale",
    "duplicate",
    "out_of_order",
    "expired",
)
_FUTURE_TOLERANCE_S = 1e-6


class TrackTable:
    def __init__(self, intruders: Intruders) -> None:
        self._tracking = intruders.tracking
        codes = sorted(c.code for c in intruders.classes.values())
        self.class_codes = np.array(codes, np.int64)
        self._code_to_col = np.full(max(codes) + 1, -1, np.int64)
        self._code_to_col[self.class_codes] = np.arange(len(codes))
        self.drops: Counter[str] = Counter()
        self.track_id = np.zeros(0, np.int64)
        self.t_obs = np.zeros(0)
        self.first_seen = np.zeros(0)
        self.pos = np.zeros((0, 3))
        self.vel = np.zeros((0, 3))
        self.votes = np.zeros((0, len(codes)), np.int64)

    @property
    def size(self) -> int:
        return int(self.track_id.shape[0])

    def ingest(self, batch: TrackBatch, now_s: float) -> None:
        if len(batch) == 0:
            return
        tr = self._tracking
        floats = np.column_stack(
            [batch.t_s, batch.x_m, batch.y_m, batch.z_m, batch.speed_m_s, batch.course_rad, batch.vz_m_s]
        )
        finite = np.isfinite(floats).all(axis=1)
        code = batch.class_code
        in_range = (code >= 0) & (code < self._code_to_col.shape[0])
        col = np.where(in_range, self._code_to_col[np.clip(code, 0, self._code_to_col.shape[0] - 1)], -1)
        reasons = (
            ("nonfinite", ~finite),
            ("negative_speed", finite & (batch.speed_m_s < 0)),
            (
                "implausible",
                finite
                & (
                    (batch.speed_m_s > tr.max_plausible_speed_m_s) | (np.abs(batch.vz_m_s) > tr.max_plausible_climb_m_s)
                ),
            ),
            ("unknown_class", col < 0),
            ("future", finite & (batch.t_s > now_s + _FUTURE_TOLERANCE_S)),
            ("stale", finite & (batch.t_s < now_s - tr.max_track_age_s)),
        )
        bad = np.zeros(len(batch), bool)
        for reason, mask in reasons:
            fresh = mask & ~bad  # each update is counted under its first reason only
            self.drops[reason] += int(fresh.sum())
            bad |= mask
        keep = np.flatnonzero(~bad)
        if keep.size == 0:
            return
        ids, t = batch.track_id[keep], batch.t_s[keep]
        order = np.lexsort((-t, ids))  # by id, newest first
        ids_sorted = ids[order]
        first = np.ones(ids_sorted.shape[0], bool)
        first[1:] = ids_sorted[1:] != ids_sorted[:-1]
        self.drops["duplicate"] += int((~first).sum())
        rows = keep[order[first]]
        self._merge(batch, rows, col[rows])

    def _merge(self, batch: TrackBatch, rows: NDArray[np.int64], cols: NDArray[np.int64]) -> None:
        ids = batch.track_id[rows]
        t = batch.t_s[rows]
        speed, course = batch.speed_m_s[rows], batch.course_rad[rows]
        pos = np.column_stack([batch.x_m[rows], batch.y_m[rows], batch.z_m[rows]])
        vel = np.column_stack([speed * np.sin(course), speed * np.cos(course), batch.vz_m_s[rows]])
        n = self.size
        idx = np.searchsorted(self.track_id, ids)
        found = idx < n
        found[found] = self.track_id[idx[found]] == ids[found]
        upd = found.copy()
        upd[found] = t[found] > self.t_obs[idx[found]]
        self.drops["out_of_order"] += int((found & ~upd).sum())
        at = idx[upd]
        self.t_obs[at] = t[upd]
        self.pos[at] = pos[upd]
        self.vel[at] = vel[upd]
        self.votes[at, cols[upd]] += 1
        new = ~found
        if new.any():
            k = int(new.sum())
            votes = np.zeros((k, self.votes.shape[1]), np.int64)
            votes[np.arange(k), cols[new]] = 1
            self.track_id = np.concatenate([self.track_id, ids[new]])
            self.t_obs = np.concatenate([self.t_obs, t[new]])
            self.first_seen = np.concatenate([self.first_seen, t[new]])
            self.pos = np.concatenate([self.pos, pos[new]])
            self.vel = np.concatenate([self.vel, vel[new]])
            self.votes = np.concatenate([self.votes, votes])
            self._select(np.argsort(self.track_id, kind="stable"))

    def expire(self, now_s: float) -> None:
        alive = self.t_obs >= now_s - self._tracking.max_track_age_s
        if not alive.all():
            self.drops["expired"] += int((~alive).sum())
            self._select(np.flatnonzero(alive))

    def _select(self, index: NDArray[np.int64]) -> None:
        self.track_id = self.track_id[index]
        self.t_obs = self.t_obs[index]
        self.first_seen = self.first_seen[index]
        self.pos = self.pos[index]
        self.vel = self.vel[index]
        self.votes = self.votes[index]

    def class_code_of(self, i: int) -> int:
        """Majority class over the updates seen so far (ties: the lower code, i.e. unknown first)."""
        return int(self.class_codes[int(np.argmax(self.votes[i]))])

    def row_of(self, track_id: int) -> int | None:
        i = int(np.searchsorted(self.track_id, track_id))
        return i if i < self.size and int(self.track_id[i]) == track_id else None
