"""Ownship kinematics per configuration: vertical take-off, cruise, bounded turns, hover, landing.

A point-mass model with the limits of Island 2: horizontal speed changes at most
``accel_m_s2`` / ``decel_m_s2``, course changes at the configuration's turn rate (fixed heading
rate for the multicopter, g tan(bank) / V for the winged ones), vertical speed at most the climb
and descent rates. Guidance is a small set of modes that mirror what an autopilot does in
mission and guided flight; the CAS's manoeuvre requests map onto them one to one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from uamcas_mav.core.inputs import OwnState
from uamcas_mav.geo.polyline import first_ahead
from uamcas_mav.islands.configurations import Configuration

Mode = Literal["landed", "takeoff", "route", "hover", "heading", "offset", "goto", "land"]
_ARRIVE_M = 3.0  # a destination reached when this close and slower than _ARRIVE_SPEED_M_S
_ARRIVE_SPEED_M_S = 1.5


@dataclass
class OwnshipState:
    t_s: float
    x_m: float
    y_m: float
    z_m: float
    speed_m_s: float
    course_rad: float
    vz_m_s: float


class Ownship:
    """One simulated ownship following a route in the mission frame, or guided targets."""

    def __init__(
        self,
        config: Configuration,
        route_xy_m: NDArray[np.float64],
        cruise_alt_m: float,
        ground_z_m: float = 0.0,
        destination_z_m: float = 0.0,
    ) -> None:
        """``ground_z_m`` / ``destination_z_m``: ground height of the start / the route's end in the frame."""
        self.config = config
        self.route = np.asarray(route_xy_m, float)
        self._pts = [(float(x), float(y)) for x, y in self.route]  # the same points as floats: read every step
        self.cruise_alt_m = cruise_alt_m
        x, y = self.route[0]
        course = math.atan2(self.route[1, 0] - x, self.route[1, 1] - y) % (2 * math.pi)
        self.s = OwnshipState(0.0, float(x), float(y), ground_z_m, 0.0, course, 0.0)
        self.mode: Mode = "landed"
        self.wp = 1  # index of the route point being flown to
        self._lead_key: tuple[int, float] | None = None  # (wp, speed) of the fly-by distance kept
        self._lead_m = 0.0
        self._rate_key, self._rate = math.nan, 0.0  # (speed, turn rate) kept
        self.target_alt_m = cruise_alt_m
        self.target_course_rad = course
        self.offset_m = 0.0
        self.offset_leg: tuple[NDArray[np.float64], NDArray[np.float64]] = (np.zeros(2), np.zeros(2))
        self.goto_xy: tuple[float, float] | None = None
        self.land_z_m = ground_z_m
        self.destination_z_m = destination_z_m
        self.takeoff_s: float | None = None
        self.touchdown_s: float | None = None
        self.path_length_m = 0.0
        self.hover_time_s = 0.0
        self.vertical_time_s = 0.0  # airborne below 1 m/s horizontally: take-off, hover, landing
        self.after_takeoff: Mode = "route"
        self.speed_limit_m_s: float | None = None  # DO_CHANGE_SPEED
        self.goto_land = True

    # ------------------------------------------------------------- commands
    def set_route(self, route_xy_m: NDArray[np.float64], cruise_alt_m: float, destination_z_m: float) -> None:
        """A new route from the current position (the autopilot's mission)."""
        here = np.array([[self.s.x_m, self.s.y_m]])
        self.route = np.vstack([here, np.asarray(route_xy_m, float)])
        self._pts = [(float(x), float(y)) for x, y in self.route]
        self.wp = 1
        self._lead_key = None  # another route: its own fly-by distances
        self.cruise_alt_m = cruise_alt_m
        self.destination_z_m = destination_z_m

    def depart(self, t_s: float, then: Mode = "route") -> None:
        """Vertical take-off to cruise altitude, then fly the route (or hover)."""
        self.mode = "takeoff"
        self.after_takeoff = then
        if self.takeoff_s is None or self.touchdown_s is not None:
            self.takeoff_s = t_s
        self.touchdown_s = None
        self.target_alt_m = self.cruise_alt_m

    def land_here(self, ground_z_m: float) -> None:
        self._start_landing(ground_z_m)

    def hover(self, alt_m: float | None = None) -> None:
        self.mode = "hover"
        self.target_alt_m = self.s.z_m if alt_m is None else alt_m

    def fly_heading(self, course_rad: float) -> None:
        self.mode = "heading"
        self.target_course_rad = course_rad

    def fly_offset(self, offset_m: float) -> None:
        """Fly parallel to the current leg, ``offset_m`` to its right (negative: left): a straight path
        along the leg as it is now (as a guided target on a real stack flies it), until resumed."""
        if self.mode != "offset":  # an increased offset keeps the same leg
            self.offset_leg = (self.route[self.wp - 1].copy(), self.route[self.wp].copy())
        self.mode = "offset"
        self.offset_m = offset_m

    def goto(self, x_m: float, y_m: float, land_z_m: float | None, alt_m: float | None = None) -> None:
        """Fly to a point; land there at ``land_z_m``, or hover on arrival when it is None."""
        self.mode = "goto"
        self.goto_xy = (x_m, y_m)
        self.goto_land = land_z_m is not None
        self.land_z_m = land_z_m if land_z_m is not None else self.land_z_m
        if alt_m is not None:
            self.target_alt_m = alt_m

    def resume(self) -> None:
        """Back to the route, towards the first waypoint still ahead (a manoeuvre may have carried
        the ownship abeam of its waypoint or past it: flying back to it would be a U-turn)."""
        self.mode = "route"
        self.target_alt_m = self.cruise_alt_m
        self._skip_passed_waypoints()

    def _skip_passed_waypoints(self) -> None:
        self.wp = first_ahead(self._pts, self.wp, (self.s.x_m, self.s.y_m))

    @property
    def landed(self) -> bool:
        return self.touchdown_s is not None

    def position_velocity(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Position and velocity (east, north, up) as ``own_state()`` gives them, without building it."""
        s = self.s
        return (
            np.array([s.x_m, s.y_m, s.z_m]),
            np.array([s.speed_m_s * math.sin(s.course_rad), s.speed_m_s * math.cos(s.course_rad), s.vz_m_s]),
        )

    def own_state(self) -> OwnState:
        s = self.s
        # where a resume would rejoin: the first waypoint not yet abeam (as the daemon judges it)
        b = self._pts[first_ahead(self._pts, self.wp, (s.x_m, s.y_m)) if self.mode != "route" else self.wp]
        resume = math.atan2(b[0] - s.x_m, b[1] - s.y_m) % (2 * math.pi)
        return OwnState(
            s.t_s,
            s.x_m,
            s.y_m,
            s.z_m,
            s.speed_m_s * math.sin(s.course_rad),
            s.speed_m_s * math.cos(s.course_rad),
            s.vz_m_s,
            s.course_rad,
            self.mode == "landed",
            resume,
        )

    # ------------------------------------------------------------- dynamics
    def steady_steps(self, dt_s: float) -> int:
        """How many whole steps of ``dt_s`` the ownship will fly in a steady state — cruise on a leg of
        its route at its cruise speed and altitude straight at the waypoint, or the vertical climb of a
        take-off or descent of a landing at its rate — before that state ends (the waypoint's turn,
        the altitude): the steps ``coast`` may take at once. 0 when it is in no steady state."""
        s, c = self.s, self.config
        if self.mode in ("takeoff", "land") and s.speed_m_s == 0.0:
            rate = c.climb_m_s if self.mode == "takeoff" else c.descent_m_s
            return max(0, int(abs(self.target_alt_m - s.z_m) / (rate * dt_s)) - 2)
        if self.mode != "route" or abs(self.target_alt_m - s.z_m) > 1e-6:
            return 0
        speed, course = self._guidance()
        if s.speed_m_s != speed or abs((course - s.course_rad + math.pi) % (2 * math.pi) - math.pi) > 1e-9:
            return 0
        b = self._pts[self.wp]
        if self.wp < len(self._pts) - 1:
            end_m = max(self._turn_lead_m(), 30.0)  # the fly-by turn
        else:  # the final leg: until the approach profile of _approach starts to brake
            end_m = speed * speed / (2.0 * 0.9 * c.decel_m_s2) + _ARRIVE_M / 2
        d = math.hypot(b[0] - s.x_m, b[1] - s.y_m) - end_m - 2.0 * speed * dt_s
        return max(0, int(d / (speed * dt_s)))

    def coast(self, steps: int, dt_s: float) -> None:
        """``steps`` steps of a steady state at once (see ``steady_steps``): what stepping would give,
        up to rounding."""
        s, c = self.s, self.config
        if self.mode in ("takeoff", "land"):
            rate = c.climb_m_s if self.mode == "takeoff" else -c.descent_m_s
            s.vz_m_s = rate
            s.z_m += rate * dt_s * steps
            self.path_length_m += abs(rate) * dt_s * steps
            for _ in range(steps):  # the same sum as stepping: timers compare against this clock
                self.vertical_time_s += dt_s
        else:
            d = s.speed_m_s * dt_s * steps
            s.x_m += d * math.sin(s.course_rad)
            s.y_m += d * math.cos(s.course_rad)
            self.path_length_m += d
        for _ in range(steps):  # t accumulates as in step(): the same clock, bit for bit
            s.t_s += dt_s

    def step(self, dt_s: float) -> None:
        s, c = self.s, self.config
        target_speed, target_course = self._guidance()
        if self.mode == "landed":
            s.t_s += dt_s
            return
        # Horizontal speed and course, rate-limited.
        dv = _clip(target_speed - s.speed_m_s, -c.decel_m_s2 * dt_s, c.accel_m_s2 * dt_s)
        s.speed_m_s = max(0.0, s.speed_m_s + dv)
        if s.speed_m_s > 0.1:
            if self._rate_key != s.speed_m_s:  # the same speed, the same turn rate (cruise, a held turn)
                self._rate_key, self._rate = s.speed_m_s, c.turn_rate_rad_s(s.speed_m_s)
            rate = self._rate * dt_s
            turn = (target_course - s.course_rad + math.pi) % (2 * math.pi) - math.pi
            s.course_rad = (s.course_rad + _clip(turn, -rate, rate)) % (2 * math.pi)
        # Vertical: approach the target altitude at the climb / descent limits.
        dz = self.target_alt_m - s.z_m
        s.vz_m_s = _clip(dz / dt_s, -c.descent_m_s, c.climb_m_s) if abs(dz) > 1e-6 else 0.0
        x0, y0, z0 = s.x_m, s.y_m, s.z_m
        s.x_m += s.speed_m_s * math.sin(s.course_rad) * dt_s
        s.y_m += s.speed_m_s * math.cos(s.course_rad) * dt_s
        s.z_m += s.vz_m_s * dt_s
        s.t_s += dt_s
        self.path_length_m += math.dist((x0, y0, z0), (s.x_m, s.y_m, s.z_m))
        if s.speed_m_s < 1.0:
            self.vertical_time_s += dt_s
            if self.mode == "hover":
                self.hover_time_s += dt_s
        self._transitions()

    def _guidance(self) -> tuple[float, float]:
        """(target speed, target course) for the current mode."""
        s, c = self.s, self.config
        if self.mode in ("landed", "takeoff", "hover", "land"):
            return 0.0, s.course_rad
        cruise = c.cruise_m_s if self.speed_limit_m_s is None else min(c.cruise_m_s, self.speed_limit_m_s)
        if self.mode == "heading":
            return cruise, self.target_course_rad
        if self.mode == "goto":
            assert self.goto_xy is not None
            return self._approach(*self.goto_xy)
        a, b = self._pts[self.wp - 1], self._pts[self.wp]
        if self.mode == "offset":
            a, b = self.offset_leg
            leg = math.atan2(b[0] - a[0], b[1] - a[1])
            # Cross-track position, + right of the leg; steer at most 30 deg to reach the offset.
            along = np.array([math.sin(leg), math.cos(leg)])
            right = np.array([along[1], -along[0]])
            xt = float(np.dot(np.array([s.x_m, s.y_m]) - a, right))
            correction = _clip((self.offset_m - xt) / 500.0, -1.0, 1.0) * math.radians(30.0)
            return cruise, (leg + correction) % (2 * math.pi)
        final = self.wp == len(self._pts) - 1
        if final:
            return self._approach(b[0], b[1])
        return cruise, math.atan2(b[0] - s.x_m, b[1] - s.y_m) % (2 * math.pi)

    def _approach(self, x: float, y: float) -> tuple[float, float]:
        """Fly to a point and stop on it with bounded deceleration."""
        s, c = self.s, self.config
        d = math.hypot(x - s.x_m, y - s.y_m)
        # 90 % of the deceleration limit, so the rate-limited speed can follow the profile to the end.
        cruise = c.cruise_m_s if self.speed_limit_m_s is None else min(c.cruise_m_s, self.speed_limit_m_s)
        speed = min(cruise, math.sqrt(2.0 * 0.9 * c.decel_m_s2 * max(d - _ARRIVE_M / 2, 0.0)))
        course = math.atan2(x - s.x_m, y - s.y_m) % (2 * math.pi) if d > 0.5 else s.course_rad
        return speed, course

    def _transitions(self) -> None:
        s = self.s
        if self.mode == "takeoff" and s.z_m >= self.cruise_alt_m - 0.01:
            self.mode = self.after_takeoff
            self.target_alt_m = self.cruise_alt_m
        elif self.mode in ("route", "offset"):
            b = self._pts[self.wp]
            d = math.hypot(b[0] - s.x_m, b[1] - s.y_m)
            final = self.wp == len(self._pts) - 1
            if final and d < _ARRIVE_M and s.speed_m_s < _ARRIVE_SPEED_M_S:
                if math.isnan(self.destination_z_m):  # a mission without a landing: hold at its end
                    s.speed_m_s = 0.0
                    self.hover(self.cruise_alt_m)
                else:
                    self._start_landing(self.destination_z_m)
            elif not final and d < max(self._turn_lead_m(), 30.0) and self.mode == "route":
                self.wp += 1
        elif self.mode == "goto":
            assert self.goto_xy is not None
            if (
                math.hypot(self.goto_xy[0] - s.x_m, self.goto_xy[1] - s.y_m) < _ARRIVE_M
                and s.speed_m_s < _ARRIVE_SPEED_M_S
            ):
                if self.goto_land:
                    self._start_landing(self.land_z_m)
                else:  # hold there, at the target altitude (which it may still be climbing or descending to)
                    s.speed_m_s = 0.0
                    self.hover(self.target_alt_m)
        elif self.mode == "land" and s.z_m <= self.target_alt_m + 0.01:
            s.z_m = self.target_alt_m
            s.speed_m_s = 0.0
            s.vz_m_s = 0.0
            self.mode = "landed"
            self.touchdown_s = s.t_s

    def _turn_lead_m(self) -> float:
        """Fly-by distance before waypoint ``wp``: R tan(turn / 2), R = V / turn rate (kept per waypoint
        and speed: asked every step, it changes only with them)."""
        key = (self.wp, self.s.speed_m_s)
        if key != self._lead_key:
            self._lead_key, self._lead_m = key, self._turn_lead_now()
        return self._lead_m

    def _turn_lead_now(self) -> float:
        a, b, c = self._pts[self.wp - 1], self._pts[self.wp], self._pts[self.wp + 1]
        turn = abs(
            (math.atan2(c[0] - b[0], c[1] - b[1]) - math.atan2(b[0] - a[0], b[1] - a[1]) + math.pi) % (2 * math.pi)
            - math.pi
        )
        speed = max(self.s.speed_m_s, 1.0)
        radius = speed / self.config.turn_rate_rad_s(speed)
        return radius * math.tan(min(turn, math.radians(170)) / 2)

    def _start_landing(self, z_m: float) -> None:
        self.s.speed_m_s = 0.0  # the last metre and a half per second are taken out in the flare to hover
        self.mode = "land"
        self.target_alt_m = z_m


def _clip(value: float, low: float, high: float) -> float:
    return low if value < low else high if value > high else value
