"""Fly a scenario in process, faster than real time: engine + ownship kinematics + intruders + sensor.

No MAVLink here: this is the adapter that drives the pure core directly, for ``uamcas decide``
and for tests. Metrics come from ground truth (the intruder set and the ownship), never from
the sensor tracks the engine sees.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from sim_vehicles.intruders import IntruderSet
from sim_vehicles.ownship import Ownship
from sim_vehicles.placement import References, build_ownship, cached_reference, intruder_specs
from sim_vehicles.sensor import DetectionSensor
from uamcas_mav.core.airborne import AirborneEngine, StepResult
from uamcas_mav.core.ground import DepartureCheck
from uamcas_mav.core.outputs import (
    Continue,
    DepartOnRoute,
    DescendAndHover,
    DivertTo,
    Hover,
    Manoeuvre,
    ParallelOffset,
    Postpone,
    ResumeRoute,
    TurnTo,
)
from uamcas_mav.core.phases import Phase
from uamcas_mav.geo.cpa import cpa, cpa_scalar
from uamcas_mav.islands import Islands
from uamcas_mav.scenario import Scenario

_GROUND_CHECK_DT_S = 1.0
_MIN_COAST_STEPS = 10


@dataclass(frozen=True)
class Event:
    t_s: float
    phase: str
    action: str
    track: int | None
    detail: str = ""


@dataclass(frozen=True)
class FlightResult:
    """One flight's metrics (ground truth). A postponed flight has no route, times or CPA (None)."""

    scenario: str
    configuration: str
    cas: bool
    seed: int
    mode: str = "inprocess"
    route: str | None = None
    destination: str | None = None
    ground_delay_s: float | None = None
    flight_time_s: float | None = None
    air_delay_s: float | None = None
    total_delay_s: float | None = None
    cpa_m: float | None = None
    cpa_horizontal_m: float | None = None
    cpa_vertical_m: float | None = None
    cpa_time_s: float | None = None
    collision: bool = False
    warning_entered: bool = False
    hover_time_s: float = 0.0
    path_length_m: float = 0.0
    energy_kwh: float | None = None  # the energy proxy (docs/campaign.md), None without power data
    events: tuple[Event, ...] = field(default=())
    counters: dict[str, int] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def apply(own: Ownship, m: Manoeuvre, islands: Islands) -> str:
    """The in-process flight-stack handler: request -> ownship guidance. Returns what was executed."""
    geo = islands.geography
    if isinstance(m, Continue):
        return "continue"
    if isinstance(m, Hover):
        own.hover()
    elif isinstance(m, DescendAndHover):
        own.hover(m.alt_m)
    elif isinstance(m, TurnTo):
        own.fly_heading(m.course_rad)
    elif isinstance(m, ParallelOffset):
        own.fly_offset(m.offset_m if m.side == "right" else -m.offset_m)
    elif isinstance(m, DivertTo):
        i = list(geo.vertiports).index(m.vertiport)
        port = geo.vertiports[m.vertiport]
        x, y = geo.vertiport_xy_m[i]
        own.goto(float(x), float(y), port.elevation_amsl_m - geo.frame.origin_alt_amsl_m)
    elif isinstance(m, ResumeRoute):
        own.resume()
    else:
        raise TypeError(f"not an airborne manoeuvre: {m!r}")
    return m.describe()


def fly(
    islands: Islands,
    scenario: Scenario,
    configuration: str,
    *,
    cas: bool = True,
    seed: int = 0,
    dt_s: float = 0.1,
    max_flight_s: float = 7200.0,
    references: References | None = None,
    coast: bool = True,
) -> FlightResult:
    """``references``: reference flights already flown with these islands (filled as it goes).
    ``coast``: skip what would decide nothing — sweeps and engine steps in a quiet sky, and steady
    stretches flown many steps at once (see the loop); False: every step stepped, for comparison."""
    geo = islands.geography
    references = {} if references is None else references  # one flight flies each reference once
    rng = np.random.default_rng(seed)
    t0 = scenario.departure_s
    intruders = IntruderSet(
        intruder_specs(islands, scenario, configuration, t0, references),
        islands.intruders,
        islands.configurations[configuration].envelope.caution_m,
        rng=rng,
    )
    s = scenario.sensor
    sensor = DetectionSensor(scenario.sensor, rng)
    sense_every = max(1, round(1.0 / (s.rate_hz * dt_s)))
    events: list[Event] = []
    counters: dict[str, int] = {}

    # ---- ground phase: the take-off delay check at V1 (only with CAS).
    route: str | None = scenario.route
    ground_delay: float | None = 0.0
    t = 0.0
    v1 = np.array([*geo.routes[scenario.route].xy_m[0], 0.0])

    def advance(until_s: float) -> None:
        """Intruders fly on while the ownship waits on the ground at V1."""
        nonlocal t
        while t < until_s - 1e-9:
            step = min(_GROUND_CHECK_DT_S, until_s - t)
            intruders.step(t, step, v1, np.zeros(3))
            t += step

    if cas and scenario.ground_check:
        other = next(r for r in geo.routes if r != scenario.route)
        check = DepartureCheck(islands, t0, (scenario.route, other))  # the planned route first, as the daemon
        while not check.done:
            advance(check.next_check_s or t)
            decision = check.step(t, sensor.sweep(t, intruders, v1))
            if decision is not None:
                events.append(
                    Event(
                        t, "ground", decision.decision.describe(), decision.decision.track_id, decision.decision.reason
                    )
                )
        final = check.decisions[-1].decision
        counters.update({f"ground_{k}": v for k, v in check.tracks.drops.items()})
        if isinstance(final, Postpone):
            return FlightResult(scenario.name, configuration, cas, seed, events=tuple(events), counters=counters)
        assert isinstance(final, DepartOnRoute)
        route, ground_delay = final.route, final.ground_delay_s
    assert route is not None
    depart_s = t0 + (ground_delay or 0.0)
    advance(depart_s)
    t = depart_s

    # ---- airborne phase.
    own = build_ownship(islands, route, configuration)
    own.s.t_s = t
    own.depart(t)
    events.append(Event(t, "clear", f"take-off on {route}", None))
    engine = AirborneEngine(islands, configuration, sensor_range_m=scenario.sensor.range_m) if cas else None
    env = islands.configurations[configuration].envelope
    best = (math.inf, math.inf, math.inf, math.nan)  # distance, horizontal, vertical, time
    collision = warning = False
    destination = geo.routes[route].via[-1]
    n = 0
    # CPA work only where it can matter: nearer than the best so far or than the warning envelope's reach.
    reach_m = math.hypot(env.warning_m, env.warning_half_height_m)
    # Coasting: where the ownship is in steady cruise, the engine idle and every intruder beyond the
    # sensor's (and any behaviour's) reach on a straight line, many steps are flown at once — the
    # same states up to rounding, the CPA over them in closed form (relative motion is linear there).
    # Without CAS nobody looks at the sensor: only the behaviours' reach bounds a coast.
    behaviour_m = max(intruders.pursue_range_m, intruders.birds.range_m)
    far_m = max(scenario.sensor.range_m, behaviour_m) if engine is not None else behaviour_m
    cfg = islands.configurations[configuration]
    cruise_m_s = cfg.cruise_m_s
    own_max_m_s = math.hypot(cfg.cruise_m_s, max(cfg.climb_m_s, cfg.descent_m_s))  # any mode, any phase
    # Sensing windows: steps on which sweeping and stepping the engine would decide nothing, so skipped
    # (the ownship and the intruders are still stepped, the CPA still watched). An idle engine (clear or
    # diverting, no track): until an intruder could come into the sensor's range. A quiet one (the same,
    # every track trusted and beyond the caution reach): until an intruder could come within that reach
    # (or any behaviour's), or cross the sensor's range (no track appears or is lost), and shorter than a
    # track's maximum age — and only for a sensor that draws no random numbers then, so that a skipped
    # sweep cannot shift the seeded stream. Steady stretches inside a window are flown at once.
    near_m = max(env.caution_reach_m, islands.configurations.vertical_envelope.caution_reach_m, behaviour_m)
    quiet_ok = (
        s.dropout_p == 0 and s.position_sigma_m == 0 and s.velocity_sigma_m_s == 0 and s.latency_s <= 0
        and near_m < s.range_m
    )  # fmt: skip
    max_gap = max(0, int((islands.intruders.tracking.max_track_age_s - 0.5) / dt_s))
    sense_at = 0  # the next step that senses
    retry_at, backoff = 0, 1  # when to look for a sensing window again, after none was found
    watch_at = 0  # the next step whose closest approach is worth computing (it cannot beat the best before)
    pos, vel = own.position_velocity()  # the own state the engine is given is built only when it is stepped

    def window() -> int:
        """Steps from now (a multiple of the sensing period) that need no sweep and no engine step."""
        assert engine is not None
        if engine.phase is not Phase.CLEAR and engine.phase is not Phase.DIVERTING:
            return 0
        if not engine.tracks.size:
            k = intruders.steps_out_of_reach(t, dt_s, pos, own_max_m_s, s.range_m) if sensor.idle else 0
        elif quiet_ok and engine.quiet:
            k = min(max_gap, intruders.steps_out_of_reach(t, dt_s, pos, own_max_m_s, near_m, s.range_m))
        else:
            return 0
        return k // sense_every * sense_every

    def fly_steady(k: int) -> None:
        """``k`` steps at once: the closest approach over them in closed form, then the states."""
        nonlocal best, t, n, pos, vel
        active = intruders.active(t)
        if active.any():
            c = cpa(intruders.pos[active] - pos, intruders.vel[active] - vel, k * dt_s)
            j = int(np.argmin(c.distance_m))
            if c.distance_m[j] < best[0]:
                best = (float(c.distance_m[j]), float(c.horizontal_m[j]), float(c.vertical_m[j]), t + float(c.t_s[j]))
        intruders.step(t, k * dt_s, pos, vel)
        own.coast(k, dt_s)
        t = own.s.t_s
        n += k
        pos, vel = own.position_velocity()

    while not own.landed and t - depart_s < max_flight_s:
        if coast and (engine is None or (engine.phase is Phase.CLEAR and not engine.tracks.size)) and sensor.idle:
            k = own.steady_steps(dt_s)
            if k >= _MIN_COAST_STEPS:
                k = min(k, intruders.steps_out_of_reach(t, dt_s, pos, cruise_m_s, far_m))
            if k >= _MIN_COAST_STEPS:
                fly_steady(k)
                continue
        if engine is not None and n >= sense_at and n % sense_every == 0:
            batch = sensor.sweep(t, intruders, pos)
            manoeuvred = False
            if len(batch) or engine.tracks.size or engine.phase is not Phase.CLEAR:
                # an idle engine (clear sky, no track, nothing seen) would decide nothing: not stepped
                result = engine.step(t, own.own_state(), batch)
                _record(events, result, own, islands)
                manoeuvred = bool(result.manoeuvres)
                for m in result.manoeuvres:
                    if isinstance(m, DivertTo):
                        destination = m.vertiport
            w = 0
            if coast and not manoeuvred and n >= retry_at and engine.phase in (Phase.CLEAR, Phase.DIVERTING):
                w = window()
                # none: look again after 2, 4 .. 16 sweeps (a window not taken only steps more, never less)
                backoff = 1 if w else min(2 * backoff, 16)
                retry_at = n + (0 if w else backoff * sense_every)
            sense_at = n + w
            if w and engine.tracks.size:  # quiet: the steady part of the window at once
                k = min(own.steady_steps(dt_s), w)
                if k >= _MIN_COAST_STEPS:
                    fly_steady(k)
                    continue
        intruders.step(t, dt_s, pos, vel)
        own.step(dt_s)
        t = own.s.t_s
        n += 1
        pos, vel = own.position_velocity()  # the next step's, too
        if n < watch_at:
            continue  # no intruder can be near enough to matter yet
        rel = intruders.relative(t, pos, vel)
        if rel is None:
            continue
        r, rv, vmax = rel
        bound = max(best[0], reach_m)
        if math.isfinite(bound):  # only those that could have come nearer than it over the step
            d2 = np.einsum("ij,ij->i", r, r)
            lim = bound + (own_max_m_s + vmax) * dt_s
            near = np.flatnonzero(d2 <= lim * lim)
            if near.size == 0:  # none: nothing to compute until one could beat the best
                watch_at = n + intruders.steps_beyond(t, dt_s, pos, own_max_m_s, bound)
                continue
            if near.size < r.shape[0]:
                r, rv = r[near], rv[near]
        if r.shape[0] == 1:  # the usual case near an encounter: one intruder, in plain floats
            back, nearest, h, v = cpa_scalar(tuple(r[0].tolist()), tuple((-rv[0]).tolist()), dt_s)
            if nearest < best[0]:
                best = (nearest, h, v, t - back)
            collision |= h <= env.collision_m and v <= env.collision_half_height_m
            warning |= h <= env.warning_m and v <= env.warning_half_height_m
            continue
        c = cpa(r, -rv, dt_s)  # looking back over the step just flown
        k = int(c.distance_m.argmin())
        nearest = float(c.distance_m[k])
        if nearest < best[0]:
            best = (nearest, float(c.horizontal_m[k]), float(c.vertical_m[k]), t - float(c.t_s[k]))
        if nearest <= reach_m:  # inside the warning envelope's reach: both flags are worth computing
            inside = (c.horizontal_m <= env.collision_m) & (c.vertical_m <= env.collision_half_height_m)
            collision |= bool(inside.any())
            warning |= bool(((c.horizontal_m <= env.warning_m) & (c.vertical_m <= env.warning_half_height_m)).any())
    if engine is not None:
        counters.update(engine.tracks.drops)
    flight_time = (own.touchdown_s - depart_s) if own.touchdown_s is not None else None
    reference = cached_reference(islands, route, configuration, dt_s, references)[0]
    air_delay = None if flight_time is None else flight_time - reference
    cpa_fields = (
        dict(zip(("cpa_m", "cpa_horizontal_m", "cpa_vertical_m", "cpa_time_s"), best, strict=True))
        if math.isfinite(best[0])
        else {}
    )
    return FlightResult(
        scenario.name,
        configuration,
        cas,
        seed,
        route=route,
        destination=destination if own.landed else None,
        ground_delay_s=ground_delay,
        flight_time_s=flight_time,
        air_delay_s=air_delay,
        total_delay_s=None if air_delay is None or ground_delay is None else ground_delay + air_delay,
        collision=collision,
        warning_entered=warning,
        hover_time_s=own.hover_time_s,
        energy_kwh=energy_kwh(islands, configuration, own.vertical_time_s, flight_time),
        path_length_m=own.path_length_m,
        events=tuple(events),
        counters=counters,
        **cpa_fields,
    )


def energy_kwh(islands: Islands, configuration: str, vertical_s: float, flight_s: float | None) -> float | None:
    """The energy proxy of a flight: hover power in vertical flight, cruise power in forward flight."""
    cfg = islands.configurations[configuration]
    if cfg.power is None or flight_s is None:
        return None
    return cfg.power.energy_kwh(vertical_s, max(flight_s - vertical_s, 0.0), cfg.cruise_m_s)


def _record(events: list[Event], result: StepResult, own: Ownship, islands: Islands) -> None:
    for ch in result.phase_changes:
        events.append(
            Event(ch.t_s, ch.target.value, f"phase {ch.source.value} -> {ch.target.value}", ch.track_id, ch.reason)
        )
    for m in result.manoeuvres:
        executed = apply(own, m, islands)
        events.append(Event(m.t_s, result.phase.value, executed, m.track_id, m.reason))
    for a in result.alerts:
        events.append(Event(a.t_s, result.phase.value, f"alert {a.level.name}", a.track_id, a.reason))
