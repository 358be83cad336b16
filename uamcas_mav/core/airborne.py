"""The airborne phase of UAM-CAS (SPEC section 3): tracks in, manoeuvre requests and alerts out.

One ``AirborneEngine`` per flight. ``step`` is pure apart from the engine's own state: the same
sequence of inputs gives the same outputs, and nothing here reads a clock or touches I/O.
Escalation is immediate; de-escalation waits ``clear_hold_s`` (tactical), ``health_check_s``
(emergency) or ``recovery_s`` (recovering), so a track on the edge of an envelope cannot make
the phase flap.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal, NamedTuple

import numpy as np

from uamcas_mav.core.direction import Geometry, classify
from uamcas_mav.core.inputs import OwnState, TrackBatch
from uamcas_mav.core.outputs import Alert, AlertLevel, DivertTo, Manoeuvre, ResumeRoute
from uamcas_mav.core.phases import Phase, PhaseChange, check_transition
from uamcas_mav.core.tactics import (
    FALLBACKS,
    Action,
    Rule,
    build,
    conflicts,
    predicted_velocity,
    rule_for,
    within_reach,
)
from uamcas_mav.core.tracks import TrackTable
from uamcas_mav.errors import EngineInputError, TimeWentBackwards
from uamcas_mav.geo.cpa import cpa
from uamcas_mav.islands import Islands
from uamcas_mav.islands.configurations import CAUTION, COLLISION, NONE, WARNING, Envelope

Health = Literal["ok", "degraded"]
_ONES3 = np.ones(3)
# Up to this many tracks every row is judged, not only those within the caution envelope's reach
# (bench_engine.py: 10 tracks, one near, ~10 us less a step; at 1,000 the near rows are few and cheaper).
JUDGE_ALL_UP_TO = 32


class StepResult(NamedTuple):
    """One step's answer. A NamedTuple, not a frozen dataclass: it is built every step, and a
    frozen dataclass's ``__init__`` costs several microseconds of ``object.__setattr__``."""

    t_s: float
    phase: Phase
    health: Health
    manoeuvres: tuple[Manoeuvre, ...]
    alerts: tuple[Alert, ...]
    phase_changes: tuple[PhaseChange, ...]
    driving_track: int | None
    live_tracks: int
    counters: Mapping[str, int]

    @property
    def clear(self) -> bool:
        """Clear of conflict *and* able to tell: a degraded CAS is never clear."""
        return self.health == "ok" and self.phase is Phase.CLEAR


HOVERING = frozenset({"hover", "descend_and_hover"})


@dataclass
class _Encounter:
    """The track that drives the manoeuvre, with its class and direction latched when first planned."""

    track_id: int
    class_name: str
    geometry: Geometry
    rule: Rule
    action: Action
    action_since_s: float
    stage: Literal["tactical", "emergency"]


class _Out:
    """What one step produces, collected as it goes."""

    __slots__ = ("alerts", "changes", "manoeuvres")

    def __init__(self) -> None:
        self.manoeuvres: list[Manoeuvre] = []
        self.alerts: list[Alert] = []
        self.changes: list[PhaseChange] = []


class AirborneEngine:
    def __init__(self, islands: Islands, configuration: str, *, sensor_range_m: float | None = None) -> None:
        """``sensor_range_m``: the detection sensor's stated range. With it, a track born inside the
        warning envelope, where a sensor that sees farther would have seen it closing, is suspect
        (docs/security.md); without it that gate is off (ADS-B forwarded by an autopilot has no range)."""
        if configuration not in islands.configurations.by_name:
            raise EngineInputError(
                f"unknown configuration {configuration!r} (one of {', '.join(islands.configurations.by_name)})"
            )
        self._islands = islands
        self._cfg = islands.configurations[configuration]
        self._hover_speed = islands.configurations.hover_speed_m_s
        self._vertical_envelope = islands.configurations.vertical_envelope
        self._params = islands.manoeuvres.airborne
        self._direction = islands.manoeuvres.direction
        self._tracking = islands.intruders.tracking
        self._class_names = {c.code: c.name for c in islands.intruders.classes.values()}
        self._tracks = TrackTable(islands.intruders)
        self._phase = Phase.CLEAR
        self._health: Health = "ok"
        self._last_t = -math.inf
        self._encounter: _Encounter | None = None
        self._diverting: DivertTo | None = None
        self._clear_since: float | None = None  # tactical: no caution threat since
        self._safe_since: float | None = None  # emergency: outside every warning envelope since
        self._recover_since: float | None = None
        self._in_collision: set[int] = set()
        self._recovered_from: int | None = None  # the track the last clear of conflict was about
        self._threat_src: tuple[np.ndarray, ...] | None = None
        self._horiz = np.zeros(0)  # this step's horizontal distances, row by row (the branches' reach check)
        self._quiet = False
        self.collision_events = 0
        self._sensor_range_m = sensor_range_m
        self._recent_births: list[tuple[float, int]] = []  # (step time, new tracks): the burst window
        self._judge_all_up_to = JUDGE_ALL_UP_TO

    @property
    def phase(self) -> Phase:
        return self._phase

    @property
    def tracks(self) -> TrackTable:
        return self._tracks

    @property
    def quiet(self) -> bool:
        """The last step saw a quiet sky: clear (or diverting), every track trusted and beyond the
        caution envelope's reach. Until a track comes that near or a new one appears, steps would
        decide nothing (what a fast-time caller may skip)."""
        return self._quiet

    def threats(self) -> dict[int, tuple[int, float, float]]:
        """Tracks inside their caution envelope (closing) or worse at the last step (valid until the
        next one): id -> (level 1 caution / 2 warning / 3 collision, horizontal m, vertical m)."""
        if self._threat_src is None:
            return {}
        ids, threat, horiz, dz = self._threat_src
        idx = np.flatnonzero(threat >= CAUTION)
        levels, h, v = threat[idx].tolist(), horiz[idx].tolist(), np.abs(dz[idx]).tolist()
        return dict(zip(ids[idx].tolist(), zip(levels, h, v, strict=True), strict=True))

    def envelope_for(self, own: OwnState) -> Envelope:
        """Forward-flight envelope, or the vertical-flight one while (nearly) hovering (SPEC Island 2)."""
        if own.ground_speed_m_s < self._hover_speed:
            return self._vertical_envelope
        return self._cfg.envelope

    # ------------------------------------------------------------------ step
    def step(self, now_s: float, own: OwnState, tracks: TrackBatch | None = None) -> StepResult:
        if not math.isfinite(now_s):
            raise EngineInputError(f"step time must be finite, got {now_s}")
        if now_s < self._last_t:
            raise TimeWentBackwards(f"step at {now_s} s after a step at {self._last_t} s")
        self._last_t = now_s
        self._threat_src = None
        self._quiet = False
        out = _Out()
        if tracks is not None:
            self._tracks.ingest(tracks, now_s)
        self._tracks.expire(now_s)

        own_ok = own.valid and now_s - own.t_s <= self._tracking.own_state_max_age_s and own.t_s <= now_s
        if not own_ok:
            if self._health == "ok":
                out.alerts.append(Alert(now_s, AlertLevel.DEGRADED, "no valid, current own position and velocity"))
            self._health = "degraded"
            self._tracks.count("degraded_steps", 1)
            self._tracks.take_births()  # not judged without an own position
            return self._result(now_s, out)
        if self._health == "degraded":
            out.alerts.append(Alert(now_s, AlertLevel.INFO, "own state valid again"))
            self._health = "ok"
        if not own.on_ground:
            self._airborne(now_s, own, out)
        elif self._tracks.has_births:
            self._tracks.take_births()  # judged in the air only (and not kept: a day on the ground is long)
        return self._result(now_s, out)

    def _result(self, now_s: float, out: _Out) -> StepResult:
        enc = self._encounter
        if self._tracks.changed:
            self._counters = MappingProxyType(dict(self._tracks.drops))
            self._tracks.changed = False
        return StepResult(
            now_s,
            self._phase,
            self._health,
            tuple(out.manoeuvres),
            tuple(out.alerts),
            tuple(out.changes),
            enc.track_id if enc else None,
            self._tracks.size,
            self._counters,
        )

    def _go(self, now_s: float, target: Phase, track_id: int | None, reason: str, out: _Out) -> None:
        if target is self._phase:
            return
        check_transition(self._phase, target)
        out.changes.append(PhaseChange(now_s, self._phase, target, track_id, reason))
        self._phase = target

    # ------------------------------------------------------------------ airborne logic
    def _airborne(self, now_s: float, own: OwnState, out: _Out) -> None:
        T = self._tracks
        env = self.envelope_for(own)
        own_col = np.array((own.x_m, own.ve_m_s, own.y_m, own.vn_m_s, own.z_m, own.vu_m_s)).reshape(3, 2)
        own_vel = own_col[:, 1]
        if T.has_births:
            self._judge_births(now_s, own, env, own_col, out)
        if T.suspect_until > -math.inf:
            self._confirm_suspects(now_s, out)
        if T.size:
            # Component-major (3, n) on the hot path: whole-row operations, no strided columns.
            pos3 = T.pos3 if T.synced_at == now_s else T.pos3 + T.vel3 * (now_s - T.t_obs)
            rel3 = pos3 - own_col[:, :1]
            horiz = np.hypot(rel3[0], rel3[1])
            if (
                (self._phase is Phase.CLEAR or self._phase is Phase.DIVERTING)
                and not self._in_collision
                and T.newest_first_seen < now_s - self._tracking.detect_window_s
                and horiz.min() > env.caution_reach_m
            ):
                self._quiet = True
                return  # quiet sky (diverting too): every track trusted and outside the caution radius
            # Only a track within the caution envelope's reach can be inside an envelope: the levels are
            # judged for those (the rest are NONE), some 20 array operations over a few rows instead of
            # every row (1,000 tracks far off and the first threat: the step that decides the most). A
            # small table is judged whole: picking its near rows costs more than judging the far ones.
            if T.size <= self._judge_all_up_to:
                near, rel_n, horiz_n, vel_n = None, rel3, horiz, T.vel3
            else:
                near = (horiz <= env.caution_reach_m).nonzero()[0]  # flatnonzero's result, without its wrappers
                rel_n, horiz_n, vel_n = rel3[:, near], horiz[near], T.vel3[:, near]
            rng = np.hypot(horiz_n, rel_n[2])
            # Range rate times range (no division: a track exactly here is simply "not diverging").
            rate_x_rng = _ONES3 @ (rel_n * (vel_n - own_col[:, 1:]))
            level = env.levels(horiz_n, rel_n[2], self._ahead(env, own, rel_n))
            # A track inside caution but diverging is no threat (clear of conflict, SPEC 3.6).
            threat_n = level - ((level == CAUTION) & (rate_x_rng > self._params.closing_tolerance_m_s * rng))
            if T.suspect_until > -math.inf:  # a suspect has alerted; it drives nothing until confirmed
                confirming = T.confirm_at if near is None else T.confirm_at[near]
                threat_n = np.where(confirming > -np.inf, NONE, threat_n)
            urgency = threat_n * 1e9 - rng  # of the rows judged: the most urgent is one of them
            if near is None:
                threat, k = threat_n, int(urgency.argmax())
                top, top_level = k, int(threat_n[k])
            else:
                threat = np.zeros(T.size, np.int64)
                threat[near] = threat_n
                k = int(urgency.argmax()) if near.size else -1
                top, top_level = (int(near[k]), int(threat_n[k])) if near.size else (-1, NONE)
            pos, rel = pos3.T, rel3.T  # (n, 3) views for the branches below
            # Kept as this step's arrays; turned into a dict only if someone asks (the daemon, at 1 Hz).
            self._threat_src = (T.track_id, threat, horiz, rel3[2]) if top_level >= CAUTION else None
        else:
            self._threat_src = None
            pos = rel = np.zeros((0, 3))
            threat = threat_n = np.zeros(0, np.int64)
            near, urgency, horiz = np.zeros(0, np.intp), np.zeros(0), np.zeros(0)
            top, top_level = -1, NONE
        self._horiz = horiz

        if top_level == COLLISION or self._in_collision:
            self._record_collisions(now_s, T.track_id[threat == COLLISION], out)
        if top_level >= WARNING:
            self._emergency(now_s, own, top, top_level, pos, env, out)
            return
        if self._phase in (Phase.EMERGENCY, Phase.COLLISION):
            self._after_emergency(now_s, own, out)
            return

        all_trusted = T.newest_first_seen < now_s - self._tracking.detect_window_s
        trusted = None if all_trusted else now_s - T.first_seen >= self._tracking.detect_window_s
        if top_level >= CAUTION:
            if trusted is None:  # the steady state: the most urgent track is a trusted one
                self._tactical(now_s, own, top, pos, env, out)
                return
            trusted_threat = (threat_n >= CAUTION) & (trusted if near is None else trusted[near])
            if trusted_threat.any():
                i = int(np.argmax(np.where(trusted_threat, urgency, -np.inf)))
                i = i if near is None else int(near[i])
                self._tactical(now_s, own, i, pos, env, out)
                return
        pending = self._pending_detect(threat, trusted, rel, own_vel, env)
        if self._phase is Phase.TACTICAL:
            # A new, untrusted track closing in, or a track the resumed flight would meet: not clear.
            if pending is not None or self._threat_after_resume(own, pos):
                self._clear_since = None
                row = self._tracks.row_of(self._encounter.track_id) if self._encounter else None
                if row is not None:  # hovering, the track may be outside the small vertical envelope
                    self._hover_timeout(now_s, own, row, pos, env, out)
                return
            enc = self._encounter
            if enc is not None and enc.action in HOVERING and own.ground_speed_m_s >= self._hover_speed:
                self._clear_since = None  # "hover, forward speed 0": judged once stopped, not while braking
                return
            self._clear_since = now_s if self._clear_since is None else self._clear_since
            if now_s - self._clear_since >= self._params.clear_hold_s:
                self._clear_of_conflict(now_s, out)
            return
        if pending is not None:
            if self._phase in (Phase.CLEAR, Phase.RECOVERING, Phase.DIVERTING):
                self._go(now_s, Phase.DETECT, int(T.track_id[pending]), "new track closing: observing", out)
            return
        if self._phase is Phase.DETECT:
            base = Phase.DIVERTING if self._diverting else Phase.CLEAR
            self._go(now_s, base, None, "no track needs avoiding", out)
        elif self._phase is Phase.RECOVERING:
            self._recover_since = now_s if self._recover_since is None else self._recover_since
            if now_s - self._recover_since >= self._params.recovery_s:
                self._go(now_s, Phase.CLEAR, None, "back on the route", out)
                self._recover_since = None

    def _judge_births(self, now_s: float, own: OwnState, env: Envelope, own_col: np.ndarray, out: _Out) -> None:
        """New tracks that are suspect: born inside the warning envelope of a sensor that sees farther
        (never seen closing), or beyond the burst limit. Each alerts at once (one line a step)."""
        T, tr = self._tracks, self._tracking
        rows = T.rows_of(T.take_births())
        if rows.size == 0:
            return
        self._recent_births = [(t, n) for t, n in self._recent_births if t > now_s - tr.burst_window_s]
        self._recent_births.append((now_s, int(rows.size)))
        window = sum(n for _, n in self._recent_births)
        rel3 = T.pos3[:, rows] + T.vel3[:, rows] * (now_s - T.t_obs[rows]) - own_col[:, :1]
        horiz = np.hypot(rel3[0], rel3[1])
        inside = np.zeros(rows.size, bool)
        if self._sensor_range_m is not None and self._sensor_range_m > env.warning_m:
            inside = env.levels(horiz, rel3[2], self._ahead(env, own, rel3)) >= WARNING
        burst = np.full(rows.size, window > tr.burst_new_tracks) & ~inside
        suspect = rows[inside | burst]
        if suspect.size == 0:
            return
        T.mark_suspect(suspect, T.first_seen[suspect] + tr.suspect_confirm_s)
        T.count("suspect_inside_warning", int(inside.sum()))
        T.count("suspect_burst", int(burst.sum()))
        then = f"suspect: no manoeuvre before {tr.suspect_confirm_s:g} s of plausible reports"
        if inside.any():
            k = int(np.argmax(inside))
            out.alerts.append(Alert(now_s, AlertLevel.WARNING, (
                f"{int(inside.sum())} new track(s) born inside the warning envelope, {horiz[k]:.0f} m away (the "
                f"sensor sees {self._sensor_range_m:.0f} m): {then}"), int(T.track_id[rows[k]])))  # fmt: skip
        if burst.any():
            k = int(np.argmax(burst))
            out.alerts.append(Alert(now_s, AlertLevel.CAUTION, (
                f"{window} new tracks within {tr.burst_window_s:g} s (more than {tr.burst_new_tracks}): "
                f"{int(burst.sum())} {then}"), int(T.track_id[rows[k]])))  # fmt: skip

    def _confirm_suspects(self, now_s: float, out: _Out) -> None:
        T = self._tracks
        done = T.confirm()
        if done.size:
            ids = ", ".join(str(int(i)) for i in T.track_id[done[:3]]) + (" ..." if done.size > 3 else "")
            out.alerts.append(Alert(now_s, AlertLevel.INFO, (
                f"{done.size} suspect track(s) confirmed ({ids}) after {self._tracking.suspect_confirm_s:g} s of "
                "plausible reports"), int(T.track_id[done[0]])))  # fmt: skip

    def _ahead(self, env: Envelope, own: OwnState, rel3: np.ndarray) -> np.ndarray | None:
        """Each track's distance ahead along the ground track: what an intersecting envelope needs."""
        speed = math.hypot(own.ve_m_s, own.vn_m_s)
        if env.shape != "intersecting" or env is not self._cfg.envelope or speed < 1.0:
            return None  # the shape is forward flight's: vertical flight keeps its circles
        return (rel3[0] * own.ve_m_s + rel3[1] * own.vn_m_s) / speed

    def _threat_after_resume(self, own: OwnState, pos: np.ndarray, rows: slice | None = None) -> bool:
        """Would a track be a threat once the ownship resumes its route?

        Judged from the resumed state (cruise altitude, cruise speed along the course to the
        active waypoint) with the forward-flight envelope: judged from a hover with the small
        vertical-flight envelope, the ownship would resume, climb or accelerate into the same
        track and flap between tactical and recovering.
        """
        vel = self._tracks.vel
        if rows is not None:
            pos, vel = pos[rows], vel[rows]
        if pos.shape[0] == 0:
            return False
        env = self._cfg.envelope
        rc = own.resume_course_rad
        course = rc if rc is not None and math.isfinite(rc) else own.heading_rad
        p_res = np.array([own.x_m, own.y_m, self._islands.geography.cruise_altitude_m])
        v_res = np.array([math.sin(course), math.cos(course), 0.0]) * self._cfg.cruise_m_s
        rel0 = pos - p_res
        relv = vel - v_res
        # Now, and one hold time after resuming: a track about to enter the caution envelope counts.
        for rel in (rel0, rel0 + relv * self._params.clear_hold_s):
            horiz = np.hypot(rel[:, 0], rel[:, 1])
            inside = (horiz <= env.caution_m) & (np.abs(rel[:, 2]) <= env.caution_half_height_m)
            if not inside.any():
                continue
            # range rate <= tolerance, as rate x range <= tolerance x range (no division, no norm call)
            rate_x_rng = np.einsum("ij,ij->i", rel, relv)
            rng = np.maximum(np.hypot(horiz, rel[:, 2]), 1e-9)
            if (inside & (rate_x_rng <= self._params.closing_tolerance_m_s * rng)).any():
                return True
        c = cpa(rel0, relv, self._params.conflict_horizon_s)
        return bool(((c.horizontal_m <= env.warning_m) & (c.vertical_m <= env.warning_half_height_m)).any())

    def _pending_detect(
        self, threat: np.ndarray, trusted: np.ndarray | None, rel: np.ndarray, own_vel: np.ndarray, env: Envelope
    ) -> int | None:
        """An untrusted track already inside the caution envelope, or on a course to pass inside it."""
        if trusted is None:
            return None  # every track is trusted
        untrusted = np.flatnonzero(~trusted)
        if untrusted.size == 0:
            return None
        inside = threat[untrusted] >= CAUTION
        c = cpa(rel[untrusted], self._tracks.vel[untrusted] - own_vel)
        entering = (c.horizontal_m <= env.caution_m) & (c.vertical_m <= env.caution_half_height_m) & (c.t_s > 0)
        hit = np.flatnonzero(inside | entering)
        return int(untrusted[hit[0]]) if hit.size else None

    def _record_collisions(self, now_s: float, ids: np.ndarray, out: _Out) -> None:
        inside = {int(i) for i in ids}
        for tid in sorted(inside - self._in_collision):
            self.collision_events += 1
            out.alerts.append(Alert(now_s, AlertLevel.COLLISION, "track inside the collision envelope (NMAC)", tid))
        self._in_collision = inside

    # ------------------------------------------------------------------ branches
    def _encounter_for(self, now_s: float, own: OwnState, i: int) -> _Encounter:
        """The latched encounter for row ``i``'s track, or a new one classified now."""
        T = self._tracks
        tid = int(T.track_id[i])
        if self._encounter is not None and self._encounter.track_id == tid:
            return self._encounter
        dt = now_s - float(T.t_obs[i])
        (x, y, _), (ve, vn, _) = T.pos3[:, i].tolist(), T.vel3[:, i].tolist()  # floats: numpy's arithmetic
        geometry = classify(own.course_rad, x + ve * dt - own.x_m, y + vn * dt - own.y_m, ve, vn, self._direction)
        class_name = self._class_names[T.class_code_of(i)]
        rule = rule_for(class_name, geometry, self._cfg)
        return _Encounter(tid, class_name, geometry, rule, rule.tactical, now_s, "tactical")

    def _tactical(self, now_s: float, own: OwnState, i: int, pos: np.ndarray, env: Envelope, out: _Out) -> None:
        tid = int(self._tracks.track_id[i])
        if (
            self._phase is Phase.RECOVERING
            and tid == self._recovered_from
            and not self._threat_after_resume(own, pos, slice(i, i + 1))
        ):
            # Hysteresis: the track we just declared clear of conflict (judged from the resumed
            # state) re-enters the caution envelope only as the ownship accelerates out of its
            # hover; by the same judgement it is still no threat, so no new encounter.
            return
        enc = self._encounter_for(now_s, own, i)
        if self._phase is Phase.DIVERTING and enc.rule.tactical == "continue":
            # The ownship has right of way: continuing is flying the diversion on (no tactical phase and a
            # second DivertTo). A track that then enters the warning envelope still gets the emergency.
            return
        self._clear_since = None
        if self._phase is Phase.TACTICAL and self._encounter is enc:
            self._hover_timeout(now_s, own, i, pos, env, out)
            return
        self._go(
            now_s,
            Phase.TACTICAL,
            enc.track_id,
            f"{enc.class_name} from {enc.geometry.direction.value} inside caution envelope",
            out,
        )
        out.alerts.append(
            Alert(
                now_s,
                AlertLevel.CAUTION,
                f"{enc.class_name} {enc.geometry.direction.value} (rows {enc.rule.row})",
                enc.track_id,
            )
        )
        self._fly(now_s, own, enc, enc.rule.tactical, i, pos, env, out)

    def _hover_timeout(self, now_s: float, own: OwnState, i: int, pos: np.ndarray, env: Envelope, out: _Out) -> None:
        """The paper's open question: after a hover time-out, avoid by a heading change instead."""
        enc = self._encounter
        limit = self._params.hover_timeout_s
        if enc is None or limit is None or enc.action not in ("hover", "descend_and_hover"):
            return
        if now_s - enc.action_since_s < limit:
            return
        away: Action = "turn_left" if enc.geometry.relative_bearing_rad > 0 else "turn_right"
        out.alerts.append(
            Alert(now_s, AlertLevel.INFO, f"hover time-out after {limit:.0f} s: heading change", enc.track_id)
        )
        self._fly(now_s, own, enc, away, i, pos, env, out)

    def _emergency(
        self, now_s: float, own: OwnState, i: int, level: int, pos: np.ndarray, env: Envelope, out: _Out
    ) -> None:
        self._safe_since = None
        tid = int(self._tracks.track_id[i])
        if level == COLLISION:
            self._go(now_s, Phase.COLLISION, tid, "track inside the collision envelope", out)
        elif self._phase is Phase.COLLISION:
            self._go(now_s, Phase.EMERGENCY, tid, "out of the collision envelope, still inside warning", out)
        enc = self._encounter_for(now_s, own, i)
        if enc.stage == "emergency" and self._encounter is enc:
            return
        if level < COLLISION:
            self._go(now_s, Phase.EMERGENCY, tid, f"{enc.class_name} inside warning envelope", out)
        out.alerts.append(
            Alert(
                now_s,
                AlertLevel.WARNING,
                f"{enc.class_name} {enc.geometry.direction.value}: emergency {enc.rule.emergency}",
                tid,
            )
        )
        enc.stage = "emergency"
        self._fly(now_s, own, enc, enc.rule.emergency, i, pos, env, out)

    def _after_emergency(self, now_s: float, own: OwnState, out: _Out) -> None:
        """Outside every warning envelope: after the health check, divert to the nearest vertiport."""
        if self._phase is Phase.COLLISION:
            self._go(now_s, Phase.EMERGENCY, None, "out of the collision envelope", out)
        self._safe_since = now_s if self._safe_since is None else self._safe_since
        if now_s - self._safe_since < self._params.health_check_s:
            return
        port = self._islands.geography.nearest_vertiport(own.x_m, own.y_m)
        tid = self._encounter.track_id if self._encounter else None
        self._diverting = DivertTo(
            now_s, tid, "emergency: all-systems check done, nearest vertiport", port.key, port.lat_deg, port.lon_deg
        )
        self._go(now_s, Phase.DIVERTING, tid, f"diverting to {port.key} {port.name}", out)
        out.manoeuvres.append(self._diverting)
        out.alerts.append(Alert(now_s, AlertLevel.INFO, f"diverting to {port.key} {port.name}", tid))
        self._encounter = None
        self._safe_since = None

    def _clear_of_conflict(self, now_s: float, out: _Out) -> None:
        tid = self._encounter.track_id if self._encounter else None
        self._recovered_from = tid
        self._encounter = None
        self._clear_since = None
        if self._diverting is not None:
            self._go(now_s, Phase.DIVERTING, tid, "clear of conflict: continuing the diversion", out)
            d = self._diverting
            out.manoeuvres.append(
                DivertTo(now_s, tid, "clear of conflict: continue diversion", d.vertiport, d.lat_deg, d.lon_deg)
            )
            return
        self._go(now_s, Phase.RECOVERING, tid, "clear of conflict", out)
        self._recover_since = None
        out.manoeuvres.append(ResumeRoute(now_s, tid, "clear of conflict: rejoin the route"))

    # ------------------------------------------------------------------ manoeuvre choice
    def _fly(
        self,
        now_s: float,
        own: OwnState,
        enc: _Encounter,
        action: Action,
        i: int,
        pos: np.ndarray,
        env: Envelope,
        out: _Out,
    ) -> None:
        """Request ``action`` unless it steers into another track's warning envelope (SPEC 3.7)."""
        horizon = self._params.conflict_horizon_s
        vel_all = self._tracks.vel
        own_pos = own.position()
        bound = max(own.ground_speed_m_s, self._cfg.cruise_m_s)  # the fastest candidate's horizontal speed
        near = within_reach(pos, vel_all, own_pos, bound, env, horizon, self._horiz)
        near[i] = False
        o_pos, o_vel = pos[near], vel_all[near]
        chosen: Action | None = None
        best: tuple[float, Action] | None = None
        for candidate in (action, *[a for a in FALLBACKS if a != action]):
            vel = predicted_velocity(candidate, own, self._cfg, self._params)
            bad = conflicts(vel, own_pos, o_pos, o_vel, env, horizon)
            if not bad.any():
                chosen = candidate
                break
            others = np.arange(self._tracks.size) != i  # the margin is judged against all of them
            margin = float(cpa(pos[others] - own_pos, vel_all[others] - vel, horizon).distance_m.min())
            if best is None or margin > best[0]:
                best = (margin, candidate)
        if chosen is None:
            assert best is not None
            chosen = best[1]
            out.alerts.append(
                Alert(
                    now_s,
                    AlertLevel.WARNING,
                    f"every manoeuvre enters another warning envelope: flying {chosen}",
                    enc.track_id,
                )
            )
        elif chosen != action:
            out.alerts.append(
                Alert(
                    now_s,
                    AlertLevel.INFO,
                    f"{action} would enter another track's warning envelope: flying {chosen}",
                    enc.track_id,
                )
            )
        enc.action, enc.action_since_s = chosen, now_s
        self._encounter = enc
        reason = f"{enc.stage} rows {enc.rule.row}: {enc.class_name} {enc.geometry.direction.value}"
        track_z = float(pos[i, 2])
        out.manoeuvres.append(
            build(
                chosen,
                now_s,
                own,
                enc.track_id,
                track_z,
                reason,
                self._cfg,
                self._params,
                env,
                self._islands.geography.frame.origin_alt_amsl_m,
            )
        )
