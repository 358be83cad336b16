"""The live track table: a struct of numpy arrays sorted by track id, updated without Python loops.

Bad updates are dropped and counted by reason, never raised: they come from the sensor, not
from the caller. Reasons: ``nonfinite`` (NaN/inf), ``negative_speed``, ``implausible`` (speed
or climb beyond the Island 3 gates, or a coordinate beyond 1e12 m), ``class_speed`` (3-D speed
beyond ``speed_gate_factor`` times the reported class's fastest: its maximum, dive or stoop),
``jump`` (a report of a known track farther from its last position than that speed allows in the
time between, plus ``jump_slack_m``: the track stays on its last plausible state), ``unknown_class``,
``future`` (observed after ``now``), ``stale`` (older than the maximum track age on arrival),
``duplicate`` (same id twice in one batch: the newest observation is kept), ``out_of_order``
(not newer than what the table has);
``expired`` counts tracks removed for not being updated within the maximum age.

Suspect tracks (``mark_suspect``, judged by the engine, which knows where the ownship is): kept and
updated like any other, each with the time it is confirmed at (``confirm_at``); the engine counts
``suspect_inside_warning``, ``suspect_burst`` and ``suspect_confirmed`` here beside the drops.

Performance: at 10 tracks numpy's per-call cost dominates (a reduction costs about 2 us here),
so the steady state of a 10 Hz sensor (every live track updated, all valid) is checked with one
range comparison over all fields and merged with plain assignments; the slow paths (drops,
duplicates, new tracks) run only when the cheap check fails.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from uamcas_mav.core.inputs import TrackBatch
from uamcas_mav.islands.intruders import Intruders

DROP_REASONS = (
    "nonfinite",
    "negative_speed",
    "implausible",
    "class_speed",
    "jump",
    "unknown_class",
    "future",
    "stale",
    "duplicate",
    "out_of_order",
    "expired",
    "degraded_steps",  # engine steps without a valid own state (not a track drop, counted beside them)
    "suspect_inside_warning",  # new tracks born inside the warning envelope of a sensor that sees farther
    "suspect_burst",  # new tracks beyond the burst limit
    "suspect_confirmed",  # suspects still reported, plausibly, when their confirmation time came
)
_FUTURE_TOLERANCE_S = 1e-6
FEW_TO_MERGE = 4  # a batch of at most this many known tracks is merged in plain floats (_merge_few)
_BIG = 1e12  # finite bound for unbounded fields, so that +-inf fails the range check


class TrackTable:
    def __init__(self, intruders: Intruders) -> None:
        tr = self._tracking = intruders.tracking
        codes = sorted(c.code for c in intruders.classes.values())
        self.class_codes = np.array(codes, np.int64)
        fastest = {c.code: max(c.max_speed_m_s, c.dive_m_s, c.stoop_m_s) for c in intruders.classes.values()}
        self._vmax = np.array([fastest[c] * tr.speed_gate_factor for c in codes])  # by class column
        self._jump_slack_m = tr.jump_slack_m
        # Quick bounds, one comparison a field in the range check: a speed and a climb each within the
        # slowest class's gate / sqrt 2 is plausible for every class (3-D); a jump of at most the slack /
        # sqrt 3 in every axis is within any reach. Reports beyond them are judged exactly, not dropped.
        quick_v = float(self._vmax.min()) / math.sqrt(2.0)
        self._quick_jump_m = tr.jump_slack_m / math.sqrt(3.0)
        self._max_speed, self._max_climb = tr.max_plausible_speed_m_s, tr.max_plausible_climb_m_s
        self._codes_f = self.class_codes.astype(np.float64)  # class codes travel as floats in a batch
        self._contiguous_codes = codes == list(range(codes[0], codes[-1] + 1))
        self.drops: dict[str, int] = dict.fromkeys(DROP_REASONS, 0)
        self.changed = True  # drops changed since the owner last looked
        self.track_id = np.zeros(0, np.int64)
        self.t_obs = np.zeros(0)
        self.first_seen = np.zeros(0)
        # Component-major (3, n): rows x, y, z (east, north, up). Row operations on contiguous rows
        # are what the hot path does; ``pos`` / ``vel`` give the (n, 3) view for everything else.
        self.pos3 = np.zeros((3, 0))
        self.vel3 = np.zeros((3, 0))
        self.votes = np.zeros((0, len(codes)), np.int64)
        self.confirm_at = np.zeros(0)  # a suspect track's confirmation time; -inf: not suspect
        self.suspect_until = -np.inf  # upper bound of confirm_at: "no suspect" in one comparison
        self._births: list[NDArray[np.int64]] = []  # ids of tracks created since take_births
        self._fresh_at = -np.inf
        self.synced_at: float | None = None
        self.newest_first_seen = -np.inf  # upper bound of first_seen: "all trusted" in one comparison
        # Range of t, x, y, z, speed, course, vz, class code (t's bounds are set per batch).
        climb = min(tr.max_plausible_climb_m_s, quick_v)
        self._lo = np.array([0.0, -_BIG, -_BIG, -_BIG, 0.0, -_BIG, -climb, codes[0]])[:, None]
        self._hi = np.array([0.0, _BIG, _BIG, _BIG, min(tr.max_plausible_speed_m_s, quick_v), _BIG, climb, codes[-1]])[
            :, None
        ]

    @property
    def size(self) -> int:
        return int(self.track_id.shape[0])

    @property
    def pos(self) -> NDArray[np.float64]:
        return self.pos3.T

    @property
    def vel(self) -> NDArray[np.float64]:
        return self.vel3.T

    def count(self, reason: str, n: int) -> None:
        if n:
            self.drops[reason] += n
            self.changed = True

    def ingest(self, batch: TrackBatch, now_s: float) -> None:
        n = len(batch)
        if n == 0:
            return
        fields = batch.fields
        self._lo[0, 0] = now_s - self._tracking.max_track_age_s
        self._hi[0, 0] = now_s + _FUTURE_TOLERANCE_S
        ids = batch.track_id
        valid = (fields >= self._lo) & (fields <= self._hi)  # NaN fails every comparison
        if not self._contiguous_codes:  # contiguous codes: the range check above is the class check
            valid[7] &= self._codes_f.take(self._codes_f.searchsorted(fields[7]), mode="clip") == fields[7]
        steady = ids.shape == self.track_id.shape
        if steady:  # every live track, each newer than the table: folded into the one check below
            valid[0] &= (ids == self.track_id) & (fields[0] > self.t_obs)
        if valid.all():
            if steady and self._no_jump(fields):
                self._update_all(batch, now_s)
                return
            rows = np.arange(n)
        else:
            if steady:  # recompute without the steady-state condition
                valid[0] = (fields[0] >= self._lo[0, 0]) & (fields[0] <= self._hi[0, 0])
            speed, vz = fields[4], fields[6]  # beyond the quick bounds: the exact gates
            with np.errstate(over="ignore", invalid="ignore"):
                valid[4] = (speed >= 0) & (speed <= self._max_speed) & (np.hypot(speed, vz) <= self._vmax_of(fields))
            valid[6] = np.abs(vz) <= self._max_climb
            ok = valid.all(axis=0)
            if not ok.all():
                self._count_drops(fields, ok, valid[7])
            rows = np.flatnonzero(ok)
            if rows.size == 0:
                return
        if rows.shape[0] == n and (n == 1 or bool((ids[1:] > ids[:-1]).all())):
            # all valid, ids strictly increasing: no duplicate to resolve
            if n > FEW_TO_MERGE or not self._merge_few(batch, now_s):
                self._merge(batch, rows, now_s)
            return
        self._merge(batch, self._newest_per_id(ids, fields[0], rows), now_s)

    def _vmax_of(self, f: NDArray[np.float64]) -> NDArray[np.float64]:
        """The speed gate of each report's class (column 7 of ``f``)."""
        return self._vmax.take(self._columns(f[7]), mode="clip")

    def _no_jump(self, f: NDArray[np.float64]) -> bool:
        """Steady state (every live track, in table order): no report beyond where its speed reaches."""
        d = f[1:4] - self.pos3
        if float(np.abs(d, out=d).max()) <= self._quick_jump_m:  # a 10 Hz sensor's tracks move metres a report
            return True
        reach = self._vmax_of(f) * (f[0] - self.t_obs) + self._jump_slack_m
        return bool(((d * d).sum(axis=0) <= reach * reach).all())

    def _columns(self, codes: NDArray[np.float64]) -> NDArray[np.int64]:
        """Vote columns of known class codes."""
        return self._codes_f.searchsorted(codes)

    def _count_drops(self, f: NDArray[np.float64], ok: NDArray[np.bool_], known_class: NDArray[np.bool_]) -> None:
        finite = np.isfinite(f[:7]).all(axis=0)
        speed, vz = f[4], f[6]
        with np.errstate(over="ignore", invalid="ignore"):  # a garbage speed overflows: counted, not warned
            too_fast = np.hypot(speed, vz) > self._vmax_of(f)
        reasons = (
            ("nonfinite", ~finite),
            ("negative_speed", speed < 0),
            (
                "implausible",
                (speed > self._max_speed) | (np.abs(vz) > self._max_climb)
                | (np.abs(f[[1, 2, 3, 5]]) > _BIG).any(axis=0),
            ),
            ("unknown_class", ~known_class),
            ("class_speed", too_fast),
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
        pos = f[1:4]  # a read-only view of the batch: the table never writes into it (see _merge)
        vel = np.empty((3, f.shape[1]))  # east, north, up; filled in place (np.array of rows costs more)
        np.multiply(f[4], np.sin(f[5]), out=vel[0])
        np.multiply(f[4], np.cos(f[5]), out=vel[1])
        vel[2] = f[6]
        return pos, vel

    def _vote(self, rows: NDArray[np.int64], cols: NDArray[np.int64], now_s: float, first_seen: NDArray) -> None:
        """Class votes count only inside the DETECT window: the class is decided there (SPEC 3.2)."""
        if self.newest_first_seen < now_s - self._tracking.detect_window_s:
            return
        young = first_seen >= now_s - self._tracking.detect_window_s
        self.votes[rows[young], cols[young]] += 1

    def _update_all(self, batch: TrackBatch, now_s: float) -> None:
        f = batch.fields
        self.t_obs = f[0]
        self._fresh_at = now_s  # every track was just updated within the maximum age: none expires now
        self.synced_at = batch.common_t_s  # every position is from this time: no extrapolation needed then
        self.pos3, self.vel3 = self._kinematics(f)
        if self.newest_first_seen >= now_s - self._tracking.detect_window_s:
            self._vote(np.arange(self.size), self._columns(f[7]), now_s, self.first_seen)

    def _own_views(self) -> None:
        """Before writing rows: the times and positions may be views of the last batch (see _update_all)."""
        if not self.pos3.flags.writeable:
            self.t_obs, self.pos3 = self.t_obs.copy(), self.pos3.copy()

    def _merge_few(self, batch: TrackBatch, now_s: float) -> bool:
        """``_merge`` of a few valid reports with increasing ids, each of a track in the table, in plain
        floats (the same arithmetic, bit for bit: tests/test_track_gates.py). The daemon steps per burst and
        most bursts hold one or two reports, where ``_merge``'s ~25 numpy calls cost ~60 us. False, with
        nothing changed, when a report is of a new track: ``_merge`` does that."""
        tid, table_n = self.track_id, self.track_id.shape[0]
        at = []
        for track in batch.track_id.tolist():
            i = int(tid.searchsorted(track))
            if i >= table_n or tid[i] != track:
                return False
            at.append(i)
        f = batch.fields
        self._own_views()
        self.synced_at = None
        pos, vel = self._kinematics(f)  # numpy's sin and cos, as _merge's
        reach_v, cols = self._vmax_of(f).tolist(), self._columns(f[7]).tolist()
        t_new, p_new = f[0].tolist(), pos.T.tolist()
        t_obs, pos3, slack = self.t_obs, self.pos3, self._jump_slack_m
        young_after = now_s - self._tracking.detect_window_s
        voting = self.newest_first_seen >= young_after
        late = jumped = 0
        for k, i in enumerate(at):
            t, last = t_new[k], float(t_obs[i])
            if not t > last:
                late += 1
                continue
            x, y, z = p_new[k]
            dx, dy, dz = x - float(pos3[0, i]), y - float(pos3[1, i]), z - float(pos3[2, i])
            reach = reach_v[k] * (t - last) + slack
            if dx * dx + dy * dy + dz * dz > reach * reach:
                jumped += 1  # kept on its last state, as in _merge
                continue
            t_obs[i] = t
            pos3[:, i] = pos[:, k]
            self.vel3[:, i] = vel[:, k]
            if voting and self.first_seen[i] >= young_after:
                self.votes[i, cols[k]] += 1
        self.count("out_of_order", late)
        self.count("jump", jumped)
        return True

    def _merge(self, batch: TrackBatch, rows: NDArray[np.int64], now_s: float) -> None:
        self.synced_at = None
        f = batch.fields[:, rows]
        ids, t, cols = batch.track_id[rows], f[0], self._columns(f[7])
        self._own_views()
        pos, vel = self._kinematics(f)
        n = self.size
        idx = np.searchsorted(self.track_id, ids)
        found = idx < n
        found[found] = self.track_id[idx[found]] == ids[found]
        upd = found.copy()
        upd[found] = t[found] > self.t_obs[idx[found]]
        self.count("out_of_order", int((found & ~upd).sum()))
        if upd.any():  # a known track's report beyond where its class's speed reaches: kept on its last state
            at = idx[upd]
            d = pos[:, upd] - self.pos3[:, at]
            reach = self._vmax_of(f[:, upd]) * (t[upd] - self.t_obs[at]) + self._jump_slack_m
            jumped = (d * d).sum(axis=0) > reach * reach
            if jumped.any():
                self.count("jump", int(jumped.sum()))
                upd[np.flatnonzero(upd)[jumped]] = False
        at = idx[upd]
        self.t_obs[at] = t[upd]
        self.pos3[:, at] = pos[:, upd]
        self.vel3[:, at] = vel[:, upd]
        new = ~found
        if new.any():
            k = int(new.sum())
            self.track_id = np.concatenate([self.track_id, ids[new]])
            self.t_obs = np.concatenate([self.t_obs, t[new]])
            self.first_seen = np.concatenate([self.first_seen, t[new]])
            self.newest_first_seen = max(self.newest_first_seen, float(t[new].max()))
            self.pos3 = np.concatenate([self.pos3, pos[:, new]], axis=1)
            self.vel3 = np.concatenate([self.vel3, vel[:, new]], axis=1)
            self.votes = np.concatenate([self.votes, np.zeros((k, self.votes.shape[1]), np.int64)])
            self.confirm_at = np.concatenate([self.confirm_at, np.full(k, -np.inf)])
            self._births.append(ids[new])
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
        self.pos3 = self.pos3[:, index]
        self.vel3 = self.vel3[:, index]
        self.votes = self.votes[index]
        self.confirm_at = self.confirm_at[index]

    @property
    def has_births(self) -> bool:
        return bool(self._births)

    def take_births(self) -> NDArray[np.int64]:
        """Ids of the tracks created since the last call (some may have expired since)."""
        born = np.concatenate(self._births) if self._births else np.zeros(0, np.int64)
        self._births = []
        return born

    def mark_suspect(self, rows: NDArray[np.int64], confirm_at: NDArray[np.float64]) -> None:
        """Rows suspect until a report at or after ``confirm_at`` (one time per row)."""
        if rows.size:
            self.confirm_at[rows] = confirm_at
            self.suspect_until = max(self.suspect_until, float(confirm_at.max()))

    def confirm(self) -> NDArray[np.int64]:
        """Suspects reported again at or after their confirmation time (every report in between passed
        the gates, or the track kept its last plausible state): no longer suspect. Their rows."""
        due = np.flatnonzero((self.t_obs >= self.confirm_at) & (self.confirm_at > -np.inf))
        self.confirm_at[due] = -np.inf
        self.count("suspect_confirmed", int(due.size))
        if not (self.confirm_at > -np.inf).any():
            self.suspect_until = -np.inf
        return due

    def rows_of(self, ids: NDArray[np.int64]) -> NDArray[np.int64]:
        """Rows of those of ``ids`` still in the table."""
        idx = np.searchsorted(self.track_id, ids)
        ok = idx < self.size
        ok[ok] = self.track_id[idx[ok]] == ids[ok]
        return idx[ok]

    def class_code_of(self, i: int) -> int:
        """Majority class over the DETECT window (ties: the lower code, i.e. unknown first)."""
        return int(self.class_codes[self.votes[i].argmax()])

    def row_of(self, track_id: int) -> int | None:
        i = int(np.searchsorted(self.track_id, track_id))
        return i if i < self.size and int(self.track_id[i]) == track_id else None
