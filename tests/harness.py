"""A closed loop for engine tests: an ideal-response ownship, scripted intruders, a perfect sensor.

Ideal response (velocity changes at once) keeps the expected sim times analytic: the tests
compute them from the truth geometry the harness records, independently of the engine.

Intruders are placed by their *relative* motion: at t = 0 the intruder is ``range0_m`` away and,
if nobody manoeuvred, would pass at ``miss_m`` (the CPA of the unmanoeuvred encounter), with a
ground velocity given by its direction class relative to the ownship's course.

``unpredictable`` intruders fly their plan until the engine's first manoeuvre, then keep closing
along the line of sight at the closing speed they had (they mirror the avoidance, SPEC Island 3)
until they are within ``stop_m``; then they turn away at their own speed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from uamcas_mav.core.airborne import AirborneEngine, StepResult
from uamcas_mav.core.inputs import OwnState, TrackBatch
from uamcas_mav.core.outputs import (
    Continue,
    DescendAndHover,
    DivertTo,
    Hover,
    Manoeuvre,
    ParallelOffset,
    ResumeRoute,
    TurnTo,
)
from uamcas_mav.geo.frame import course_of
from uamcas_mav.islands import Islands

DT_S = 0.1
_DIRECTION_RAD = {"head-on": math.pi, "right": -math.pi / 2, "left": math.pi / 2, "same-direction": 0.0}


@dataclass
class IdealOwnship:
    pos: np.ndarray
    vel: np.ndarray
    route_course_rad: float
    cruise_m_s: float
    cruise_alt_m: float
    climb_m_s: float
    descent_m_s: float
    target_alt_m: float
    offset_goal_m: float = 0.0
    offset_origin: np.ndarray | None = None
    goto: np.ndarray | None = None

    def own_state(self, t_s: float) -> OwnState:
        heading = (
            float(course_of(self.vel[0], self.vel[1])) if math.hypot(*self.vel[:2]) > 0.5 else self.route_course_rad
        )
        return OwnState(t_s, *self.pos, *self.vel, heading, False, self.route_course_rad)

    def apply(self, m: Manoeuvre) -> None:
        c = self.route_course_rad
        if isinstance(m, Continue):
            return
        if isinstance(m, Hover | DescendAndHover):
            self.vel = np.zeros(3)
            self.target_alt_m = m.alt_m if isinstance(m, DescendAndHover) else self.pos[2]
        elif isinstance(m, TurnTo):
            self.vel = self.cruise_m_s * np.array([math.sin(m.course_rad), math.cos(m.course_rad), 0.0])
        elif isinstance(m, ParallelOffset):
            side = 1.0 if m.side == "right" else -1.0
            k = c + side * math.radians(30)
            self.vel = self.cruise_m_s * np.array([math.sin(k), math.cos(k), 0.0])
            self.offset_goal_m, self.offset_origin = side * m.offset_m, self.pos.copy()
        elif isinstance(m, ResumeRoute):
            self.vel = self.cruise_m_s * np.array([math.sin(c), math.cos(c), 0.0])
            self.target_alt_m = self.cruise_alt_m
        elif isinstance(m, DivertTo):
            self.goto = np.array([math.nan, math.nan])  # the direction is set by the test's geography

    def step(self, dt: float) -> None:
        dz = self.target_alt_m - self.pos[2]
        self.vel[2] = float(np.clip(dz / dt, -self.descent_m_s, self.climb_m_s)) if abs(dz) > 1e-9 else 0.0
        self.pos = self.pos + self.vel * dt
        if self.offset_origin is not None:
            right = np.array([math.cos(self.route_course_rad), -math.sin(self.route_course_rad)])
            if abs(float(np.dot(self.pos[:2] - self.offset_origin[:2], right))) >= abs(self.offset_goal_m):
                c = self.route_course_rad
                self.vel[:2] = self.cruise_m_s * np.array([math.sin(c), math.cos(c)])
                self.offset_origin = None


@dataclass
class ScriptedIntruder:
    track_id: int
    class_code: int
    pos: np.ndarray
    vel: np.ndarray
    unpredictable: bool
    speed_m_s: float
    stop_m: float
    closing_m_s: float = 0.0
    state: str = "plan"  # plan -> pursue -> away

    def step(self, dt: float, own: IdealOwnship, manoeuvred: bool) -> None:
        if self.unpredictable and self.state != "away":
            rel = own.pos - self.pos
            rng = float(np.linalg.norm(rel))
            los = rel / max(rng, 1e-9)
            if self.state == "plan" and manoeuvred:
                self.state = "pursue"
                self.closing_m_s = max(float(np.dot(self.vel - own.vel, los)), 10.0)
            if self.state == "pursue":
                if rng <= self.stop_m:
                    self.state = "away"
                    self.vel = -los * self.speed_m_s
                else:
                    self.vel = own.vel + los * self.closing_m_s
        self.pos = self.pos + self.vel * dt


@dataclass
class Log:
    t: list[float] = field(default_factory=list)
    rel: list[np.ndarray] = field(default_factory=list)
    own_speed: list[float] = field(default_factory=list)
    results: list[StepResult] = field(default_factory=list)

    def changes(self) -> list[tuple[float, str]]:
        return [(round(c.t_s, 6), c.target.value) for r in self.results for c in r.phase_changes]

    def manoeuvres(self) -> list[Manoeuvre]:
        return [m for r in self.results for m in r.manoeuvres]

    def first_time(self, phase: str) -> float | None:
        return next((t for t, p in self.changes() if p == phase), None)


def ungated(islands: Islands) -> Islands:
    """The islands with the track table's plausibility gates (class speed, jump) opened wide: for tests
    of the decision tree whose scripted intruders are geometry, not physics — a pursuer that keeps pace
    with a 67 m/s tilt-rotor, an id re-placed anywhere at once. The gates have tests of their own."""
    tr = dataclasses.replace(islands.intruders.tracking, speed_gate_factor=1e6, jump_slack_m=1e12)
    return dataclasses.replace(islands, intruders=dataclasses.replace(islands.intruders, tracking=tr))


def start_state(islands: Islands, configuration: str, location: str) -> IdealOwnship:
    """The ownship 500 m before a conflict location, on the route, at cruise."""
    geo = islands.geography
    cfg = islands.configurations[configuration]
    lat, lon, course = geo.location_point(location)
    x, y, _ = geo.frame.to_local(lat, lon, 0.0)
    along = np.array([math.sin(course), math.cos(course), 0.0])
    pos = np.array([float(x), float(y), geo.cruise_altitude_m]) - along * 500.0
    return IdealOwnship(
        pos,
        along * cfg.cruise_m_s,
        course,
        cfg.cruise_m_s,
        geo.cruise_altitude_m,
        cfg.climb_m_s,
        cfg.descent_m_s,
        geo.cruise_altitude_m,
    )


def place(
    own: IdealOwnship,
    track_id: int,
    class_code: int,
    direction: str,
    speed_m_s: float,
    range0_m: float,
    miss_m: float,
    unpredictable: bool,
    stop_m: float,
    dz_m: float = 0.0,
) -> ScriptedIntruder:
    """An intruder at ``range0_m`` whose unmanoeuvred CPA is ``miss_m`` (+ right, - left of its path)."""
    c = own.route_course_rad + _DIRECTION_RAD[direction]
    u = speed_m_s * np.array([math.sin(c), math.cos(c), 0.0])
    w = u - own.vel
    w_hat = w / np.linalg.norm(w)
    n = np.array([-w_hat[1], w_hat[0], 0.0])  # a perpendicular of the relative path
    along = math.sqrt(max(range0_m**2 - miss_m**2, 0.0))
    # Pass on the side that matches the direction class: from the right on our right, else on our left.
    want_right = direction == "right"
    rel0 = miss_m * n - along * w_hat
    bearing_right = (rel0[0] * math.cos(own.route_course_rad) - rel0[1] * math.sin(own.route_course_rad)) > 0
    if bearing_right != want_right:
        rel0 = -miss_m * n - along * w_hat
    rel0[2] = dz_m
    return ScriptedIntruder(track_id, class_code, own.pos + rel0, u, unpredictable, speed_m_s, stop_m)


def run(
    engine: AirborneEngine,
    own: IdealOwnship,
    intruders: list[ScriptedIntruder],
    islands: Islands,
    until_s: float = 600.0,
    stop_when_clear: bool = True,
) -> Log:
    log = Log()
    t = 0.0
    manoeuvred = False
    ports = islands.geography.vertiport_xy_m
    keys = list(islands.geography.vertiports)
    while t <= until_s + 1e-9:
        batch = TrackBatch.of(
            [i.track_id for i in intruders],
            t,
            [i.pos[0] for i in intruders],
            [i.pos[1] for i in intruders],
            [i.pos[2] for i in intruders],
            [math.hypot(i.vel[0], i.vel[1]) for i in intruders],
            [float(course_of(i.vel[0], i.vel[1])) for i in intruders],
            [i.vel[2] for i in intruders],
            [i.class_code for i in intruders],
        )
        result = engine.step(t, own.own_state(t), batch)
        log.t.append(t)
        log.rel.append(np.array([i.pos - own.pos for i in intruders]))
        log.own_speed.append(math.hypot(*own.vel[:2]))
        log.results.append(result)
        for m in result.manoeuvres:
            own.apply(m)
            if isinstance(m, DivertTo):
                target = ports[keys.index(m.vertiport)]
                d = target - own.pos[:2]
                own.vel[:2] = own.cruise_m_s * d / np.linalg.norm(d)
                own.offset_origin = None
            manoeuvred = True  # unpredictable intruders react to any decision, "continue" included
        if stop_when_clear and (
            result.phase.value == "diverting"
            or (
                result.phase.value == "clear"
                and log.first_time("recovering") is not None
                and t - _last_change(log) > 30.0
            )
        ):
            break
        for i in intruders:
            i.step(DT_S, own, manoeuvred)
        own.step(DT_S)
        t = round(t + DT_S, 9)
    return log


def _last_change(log: Log) -> float:
    ch = log.changes()
    return ch[-1][0] if ch else 0.0
