"""The live track table: a struct of numpy arrays sorted by track id, updated without Python loops.

Bad updates are dropped and counted by reason, never raised: they come from the sensor, not
from the caller. Reasons: ``nonfinite`` (NaN/inf), ``negative_speed``, ``implausible`` (speed
or climb beyond the Island 3 gates, or a coordinate beyond 1e12 m), ``unknown_class``,
``future`` (observed after ``now``), ``stale`` (older than the maximum track age on arrival),
``duplicate`` (same id twice in one batch: the newest observation is kept), ``out_of_order``
(not newer than what the table has);
``expired`` counts tracks removed for not being updated within the maximum age.

Performance: at 10 tracks numpy's per-call cost dominates (a reduction costs about 2 us here),
so the steady state of a 10 Hz sensor (every live track updated, all valid) is checked with one
range comparison over all fields and merged with plain assignments; the slow paths (drops,
duplicates, new tracks) run only when the cheap check fails.
"""

from __future__ import annotations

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
    "degraded_steps",  # engine steps without a valid own state (not a track drop, counted beside them)
)
_FUTURE_TOLERANCE_S = 1e-6
_BIG = 1e12  # finite bound for unbounded fields, so that +-inf fails the range check


class TrackTable:
    def __init__(self, intruders: Intruders) -> None:
        tr = self._tracking = intruders.tracking
        codes = sorted(c.code for c in intruders.classes.values())
        self.class_codes = np.array(codes, np.int64)
        # Column of each class code, looked up at code + 1 with clipping: codes below 0 or above
        # the largest land on the -1 sentinels at both ends.
        self._lut = np.full(max(codes) + 3, -1.0)
        self._lut[self.class_codes + 1] = np.arange(len(codes))
        self.drops: dict[str, int] = dict.fromkeys(DROP_REASONS, 0)
        self.changed = True  # drops changed since the owner last looked
        self.track_id = np.zeros(0, np.int64)
        self.t_obs = np.zeros(0)
        self.first_seen = np.zeros(0)
        self.pos = np.zeros((0, 3))
        self.vel = np.zeros((0, 3))
        self.votes = np.zeros((0, len(codes)), np.int64)
        self._fresh_at = -np.inf
        self.synced_at: float | None = None
        self.newest_first_seen = -np.inf  # upper bound of first_seen: "all trusted" in one comparison
        # Range of t, x, y, z, speed, course, vz, class column (t's bounds are set per batch).
        self._lo = np.array([0.0, -_BIG, -_BIG, -_BIG, 0.0, -_BIG, -tr.max_plausible_climb_m_s, 0.0])[:, None]
        self._hi = np.array(
            [0.0, _BIG, _BIG, _BIG, tr.max_plausible_speed_m_s, _BIG, tr.max_plausible_climb_m_s, _BIG]
        )[:, None]

    @property
    def size(self) -> int:
        return int(self.track_id.shape[0])

    def count(self, reason: str, n: int) -> None:
        if n:
            self.drops[reason] += n
            self.changed = True

    def ingest(self, batch: TrackBatch, now_s: float) -> None:
        n = len(batch)
        if n == 0:
            return
        col = self._lut.take(batch.class_code + 1, mode="clip")
        fields = np.array(
            [batch.t_s, batch.x_m, batch.y_m, batch.z_m, batch.speed_m_s, batch.course_rad, batch.vz_m_s, col]
        )
        self._lo[0, 0] = now_s - self._tracking.max_track_age_s
        self._hi[0, 0] = now_s + _FUTURE_TOLERANCE_S
        valid = (fields >= self._lo) & (fields <= self._hi)  # NaN fails every comparison
        ids = batch.track_id
        if valid.all():
            if ids.shape == self.track_id.shape and ((ids == self.track_id) & (batch.t_s > self.t_obs)).all():
                self._update_all(batch, fields, now_s)  # the steady state: every live track, newer
                return
            rows = np.arange(n)
        else:
            ok = valid.all(axis=0)
            self._count_drops(fields, ok)
            rows = np.flatnonzero(ok)
            if rows.size == 0:
                return
        self._merge(batch, self._newest_per_id(ids, batch.t_s, rows), fields, now_s)

    def _count_drops(self, f: NDArray[np.float64], ok: NDArray[np.bool_]) -> None:
        finite = np.isfinite(f).all(axis=0)
        speed, vz = f[4], f[6]
        reasons = (
            ("nonfinite", ~finite),
            ("negative_speed", speed < 0),
            (
                "implausible",
                (speed > self._hi[4, 0]) | (np.abs(vz) > self._hi[6, 0]) | (np.abs(f[[1, 2, 3, 5]]) > _BIG).any(axis=0),
            ),
            ("unknown_class", f[7] < 0),
            ("future", f[0] > self._hi[0, 0]),
            ("stale", f[0] < self._lo[0, 0]),
        )
        counted = ok.copy()
        for reason, mask in reasons:
            self.count(reason, int((mask & ~counted).sum()))  # each update under its first reason
            counted |= mask

    def _newest_per_id(
        self, ids: NDArray[np.int64], t: NDArray[np.float64], rows: NDArray[np.int64]
    ) -> NDArray[np.int64]:
        ids, t = ids[rows], t[rows]
        order = np.lexsort((-t, ids))  # by id, newest first
        ids_sorted = ids[order]
        first = np.ones(ids_sorted.shape[0], bool)
        first[1:] = ids_sorted[1:] != ids_sorted[:-1]
        self.count("duplicate", int((~first).sum()))
        return rows[order[first]]

    @staticmethod
    def _kinematics(f: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        pos = f[1:4].T  # a view of this batch's own field array, never of the caller's data
        vel = np.empty((f.shape[1], 3))
        np.multiply(f[4], np.sin(f[5]), out=vel[:, 0])
        np.multiply(f[4], np.cos(f[5]), out=vel[:, 1])
        vel[:, 2] = f[6]
        return pos, vel

    def _vote(self, rows: NDArray[np.int64], cols: NDArray[np.float64], now_s: float, first_seen: NDArray) -> None:
        """Class votes count only inside the DETECT window: the class is decided there (SPEC 3.2)."""
        if self.newest_first_seen < now_s - self._tracking.detect_window_s:
            return
        young = first_seen >= now_s - self._tracking.detect_window_s
        self.votes[rows[young], cols[young].astype(np.int64)] += 1

    def _update_all(self, batch: TrackBatch, f: NDArray[np.float64], now_s: float) -> None:
        self.t_obs = batch.t_s.copy()
        self._fresh_at = now_s  # every track was just updated within the maximum age: none expires now
        self.synced_at = batch.common_t_s  # every position is from this time: no extrapolation needed then
        self.pos, self.vel = self._kinematics(f)
        if self.newest_first_seen >= now_s - self._tracking.detect_window_s:
            self._vote(np.arange(self.size), f[7], now_s, self.first_seen)

    def _merge(self, batch: TrackBatch, rows: NDArray[np.int64], fields: NDArray[np.float64], now_s: float) -> None:
        self.synced_at = None
        f = fields[:, rows]
        ids, t, cols = batch.track_id[rows], f[0], f[7]
        pos, vel = self._kinematics(f)
        n = self.size
        idx = np.searchsorted(self.track_id, ids)
        found = idx < n
        found[found] = self.track_id[idx[found]] == ids[found]
        upd = found.copy()
        upd[found] = t[found] > self.t_obs[idx[found]]
        self.count("out_of_order", int((found & ~upd).sum()))
        at = idx[upd]
        self.t_obs[at] = t[upd]
        self.pos[at] = pos[upd]
        self.vel[at] = vel[upd]
        new = ~found
        if new.any():
            k = int(new.sum())
            self.track_id = np.concatenate([self.track_id, ids[new]])
            self.t_obs = np.concatenate([self.t_obs, t[new]])
            self.first_seen = np.concatenate([self.first_seen, t[new]])
            self.newest_first_seen = max(self.newest_first_seen, float(t[new].max()))
            self.pos = np.concatenate([self.pos, pos[new]])
            self.vel = np.concatenate([self.vel, vel[new]])
            self.votes = np.concatenate([self.votes, np.zeros((k, self.votes.shape[1]), np.int64)])
            self._select(np.argsort(self.track_id, kind="stable"))
            # Rows moved: find the updated and the new rows again, then vote once for each.
            at = np.searchsorted(self.track_id, ids[upd])
            new_at = np.searchsorted(self.track_id, ids[new])
        else:
            new_at = np.zeros(0, np.int64)
        rows_all = np.concatenate([at, new_at])
        self._vote(rows_all, np.concatenate([cols[upd], cols[new]]), now_s, self.first_seen[rows_all])

    def expire(self, now_s: float) -> None:
        if now_s == self._fresh_at:
            return
        if self.size and self.t_obs.min() < now_s - self._tracking.max_track_age_s:
            alive = self.t_obs >= now_s - self._tracking.max_track_age_s
            self.count("expired", int((~alive).sum()))
            self._select(np.flatnonzero(alive))

    def _select(self, index: NDArray[np.int64]) -> None:
        self.track_id = self.track_id[index]
        self.t_obs = self.t_obs[index]
        self.first_seen = self.first_seen[index]
        self.pos = self.pos[index]
        self.vel = self.vel[index]
        self.votes = self.votes[index]

    def class_code_of(self, i: int) -> int:
        """Majority class over the DETECT window (ties: the lower code, i.e. unknown first)."""
        return int(self.class_codes[int(np.argmax(self.votes[i]))])

    def row_of(self, track_id: int) -> int | None:
        i = int(np.searchsorted(self.track_id, track_id))
        return i if i < self.size and int(self.track_id[i]) == track_id else None
