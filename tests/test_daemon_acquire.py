"""The daemon's new sans-IO rooms for real flight stacks: the stream manager, the parameter reader and
the vehicle-limit check, the flight-phase table, the one airborne judgement, the stacks' mission
conventions, and intruders placed relative to a real flight (``sim_vehicles.follow``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_vehicles.follow import FlightFollower
from uamcas_mav.daemon import limits
from uamcas_mav.daemon.flight import (
    EVENTS,
    TRANSITIONS,
    FlightPhase,
    FlightPhases,
    IllegalFlightTransition,
    Trigger,
    judge,
)
from uamcas_mav.daemon.inputs import OwnTracker
from uamcas_mav.daemon.params import ParamReader
from uamcas_mav.daemon.stacks import ArduPilotHandler, Px4Handler
from uamcas_mav.daemon.streams import ACK_TIMEOUT_S, MAX_ATTEMPTS, WANTED, StreamManager
from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.route_mission import route_mission, stack_mission
from uamcas_mav.scenario import load_scenario

M = mavlink
GPI, ADSB = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_ADSB_VEHICLE
SCENARIO_5 = "scenarios/airborne/05_drone_headon_predictable.toml"


def mav():
    return Codec(1, 196).mav


def interval_of(msg) -> int:
    assert msg.get_type() == "COMMAND_LONG" and msg.command == M.MAV_CMD_SET_MESSAGE_INTERVAL
    return int(msg.param1)


# ---------------------------------------------------------------------------- streams
def test_streams_are_requested_one_at_a_time_and_each_answer_moves_on() -> None:
    s = StreamManager(mav(), (1, 1))
    out = s.start(0.0)
    assert [interval_of(m) for m in out] == [WANTED[0].msg_id]  # one in flight: an ACK does not name the message
    assert out[0].param2 == pytest.approx(1e6 / WANTED[0].rate_hz)
    seen = [WANTED[0].msg_id]
    for _ in WANTED[1:]:
        ours, out = s.on_ack(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_RESULT_ACCEPTED, 0.1)
        assert ours
        seen.append(interval_of(out[0]))
    assert seen == [w.msg_id for w in WANTED]
    ours, out = s.on_ack(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_RESULT_ACCEPTED, 0.2)
    assert out[0].command == M.MAV_CMD_REQUEST_MESSAGE and int(out[0].param1) == M.MAVLINK_MSG_ID_HOME_POSITION
    assert s.on_ack(M.MAV_CMD_REQUEST_MESSAGE, M.MAV_RESULT_ACCEPTED, 0.3) == (True, [])
    assert {v["request"] for v in s.report(0.3).values()} == {"requested"}
    assert s.on_ack(M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_ACCEPTED, 0.3) == (False, [])  # a manoeuvre's, not ours


def test_unsupported_falls_back_to_request_data_stream_once_per_group_and_denied_is_recorded() -> None:
    s = StreamManager(mav(), (1, 1))
    s.start(0.0)
    fallbacks = []
    for w in WANTED:
        result = M.MAV_RESULT_DENIED if w.msg_id == ADSB else M.MAV_RESULT_UNSUPPORTED
        _, out = s.on_ack(M.MAV_CMD_SET_MESSAGE_INTERVAL, result, 0.0)
        fallbacks += [m for m in out if m.get_type() == "REQUEST_DATA_STREAM"]
    groups = [m.req_stream_id for m in fallbacks]
    assert sorted(groups) == sorted({w.group for w in WANTED if w.group is not None})  # each group once
    assert all(m.start_stop == 1 and m.req_message_rate > 0 for m in fallbacks)
    report = s.report(0.0)
    assert report["ADSB_VEHICLE"]["request"] == "denied" and report["GLOBAL_POSITION_INT"]["request"] == "data_stream"
    assert report["EXTENDED_SYS_STATE"]["request"] == "no_answer"  # no group carries it


def test_an_unanswered_request_is_retried_then_given_up_to_the_fallback() -> None:
    s = StreamManager(mav(), (1, 1))
    out = s.start(0.0)
    t, sent = 0.0, [out[0]]
    for _ in range(MAX_ATTEMPTS):
        t += ACK_TIMEOUT_S
        sent += s.poll(t)
    gpi = [m for m in sent if m.get_type() == "COMMAND_LONG" and int(m.param1) == GPI]
    assert len(gpi) == MAX_ATTEMPTS and [m.confirmation for m in gpi] == list(range(MAX_ATTEMPTS))
    assert any(m.get_type() == "REQUEST_DATA_STREAM" and m.req_stream_id == M.MAV_DATA_STREAM_POSITION for m in sent)


def test_a_stream_that_stops_is_requested_again_but_traffic_never_goes_stale() -> None:
    s = StreamManager(mav(), (1, 1))
    s.start(0.0)
    for _ in range(len(WANTED) + 1):
        s.on_ack(M.MAV_CMD_SET_MESSAGE_INTERVAL if _ < len(WANTED) else M.MAV_CMD_REQUEST_MESSAGE, 0, 0.0)
    for t in np.arange(0.0, 2.0, 0.1):
        for w in WANTED:
            s.seen(w.msg_id, float(t))
    assert all(s.live(2.0).values())
    assert s.poll(4.5) == []  # 2.6 s of silence: within STALE_MIN_S (and 1 Hz streams within 5 periods)
    out = s.poll(30.0)  # everything silent for 28 s
    assert [interval_of(m) for m in out] == [GPI]  # one at a time again, the own state first
    assert s.stats["rerequested_GLOBAL_POSITION_INT"] == 1 and "rerequested_ADSB_VEHICLE" not in s.stats
    assert s.live(30.0)["ADSB_VEHICLE"] and not s.live(30.0)["GLOBAL_POSITION_INT"]


# ---------------------------------------------------------------------------- parameters and limits
def test_param_reader_matches_by_name_and_reports_the_absent() -> None:
    m = mav()
    r = ParamReader(m, (1, 1))
    out = r.read(["WPNAV_SPEED", "NO_SUCH"], 0.0)
    assert [x.param_id for x in out] == ["WPNAV_SPEED", "NO_SUCH"] and not r.done
    # ArduPilot answers an unknown name with some other parameter: never taken by order
    assert not r.on_value(m.param_value_encode(b"STAT_RUNTIME", 216.0, 9, 1368, 65535))
    assert r.on_value(m.param_value_encode(b"WPNAV_SPEED", 1500.0, 4, 1368, 3))
    assert [x.param_id for x in r.poll(1.0)] == ["NO_SUCH"]
    r.poll(2.0)
    r.poll(3.0)
    assert r.done and r.values == {"WPNAV_SPEED": 1500.0} and r.absent == {"NO_SUCH"}


def test_limits_flag_a_slow_descent_and_any_cruise_mismatch_not_a_fast_climb(islands) -> None:
    multicopter = islands.configurations["multicopter"]  # 30.6 m/s, climb 2.5, descent 2.0
    px4 = Px4Handler(mav(), islands.geography.frame).limits
    found = limits.check(px4, {"MPC_XY_CRUISE": 5.0, "MPC_Z_VEL_MAX_UP": 3.0, "MPC_Z_VEL_MAX_DN": 1.5}, multicopter)
    by = {f.quantity: f for f in found}
    assert by["descent_m_s"].short and by["descent_m_s"].stack_value == 1.5 and by["descent_m_s"].assumed == 2.0
    assert by["cruise_m_s"].short and by["cruise_m_s"].describe() == "cruise 5.0 m/s (MPC_XY_CRUISE) vs 30.6 assumed"
    assert "climb_m_s" not in by  # faster than assumed: fine
    copter = ArduPilotHandler(mav(), islands.geography.frame, M.MAV_TYPE_QUADROTOR).limits
    fast = limits.check(copter, {"WPNAV_SPEED": 4000, "WPNAV_SPEED_UP": 250, "WPNAV_SPEED_DN": 200}, multicopter)
    assert [(f.quantity, f.short) for f in fast] == [("cruise_m_s", False)]  # faster: envelopes too small
    plane = ArduPilotHandler(mav(), islands.geography.frame, M.MAV_TYPE_FIXED_WING).limits
    assert limits.check(plane, {"TRIM_ARSPD_CM": 3330}, islands.configurations["lift_cruise"]) == []


# ---------------------------------------------------------------------------- flight phases
def test_flight_phase_table_is_complete_and_enforced() -> None:
    assert set(TRANSITIONS) == set(FlightPhase)
    for source, targets in TRANSITIONS.items():
        assert source not in targets and targets
    f = FlightPhases()
    f.to(FlightPhase.WATCHING, "no departure")
    with pytest.raises(IllegalFlightTransition):
        f.to(FlightPhase.LANDED, "never flew")
    f.to(FlightPhase.AIRBORNE, "acquired")
    f.to(FlightPhase.LANDED, "touched down")
    f.to(FlightPhase.AIRBORNE, "the next flight")
    assert f.flights == 2 and f.in_charge


def test_the_flight_phases_are_driven_by_triggers() -> None:
    """EVENTS, in the manner of h11's: every legal change has a trigger, a trigger a phase does not list
    changes nothing there, and a reboot goes back to WAITING from everywhere else."""
    P, T = FlightPhase, Trigger
    assert {(source, target) for (source, _), target in EVENTS.items()} == {
        (source, target) for source, targets in TRANSITIONS.items() for target in targets
    }
    assert all(EVENTS[(phase, T.REBOOTED)] is P.WAITING for phase in P if phase is not P.WAITING)
    f = FlightPhases()
    assert f.fire(T.TOUCHED_DOWN, "never flew") is None and f.phase is P.WAITING  # nothing to do here
    assert f.fire(T.REBOOTED, "again") is None
    f.fire(T.DEPARTURE_TO_RUN, "departure check")
    f.fire(T.POSTPONED, "postponed")
    assert f.phase is P.WATCHING
    assert f.fire(T.OUTSIDE_MISSION, "airborne in LOITER") is None and f.phase is P.WATCHING  # said, not flown
    ch = f.fire(T.MISSION_TAKE_OFF, "flight acquired")
    assert (ch.source, ch.target, f.flights) == (P.WATCHING, P.AIRBORNE, 1)
    f.fire(T.TOUCHED_DOWN, "touched down")
    f.fire(T.REBOOTED, "autopilot rebooted")
    assert f.phase is P.WAITING


@given(st.sampled_from(FlightPhase), st.booleans(), st.booleans(), st.booleans(), st.booleans())
def test_the_judged_trigger_is_the_vehicle_s_state(phase, own_state, on_ground, in_mission, departure) -> None:
    """What ``judge`` says, read from the vehicle's reports alone: a take-off, a touch-down, the first own
    state's three outcomes; the trigger it gives, if the phase lists it, is a legal change."""
    P, T = FlightPhase, Trigger
    t = judge(phase, own_state=own_state, on_ground=on_ground, in_mission=in_mission, departure_to_run=departure)
    if phase is P.WAITING:
        expected = None if not own_state else (T.FOUND_FLYING if not on_ground else
                                                T.DEPARTURE_TO_RUN if departure else T.NO_DEPARTURE)  # fmt: skip
    elif phase is P.DEPARTURE:
        expected = None if on_ground else T.TOOK_OFF
    elif phase is P.AIRBORNE:
        expected = T.TOUCHED_DOWN if on_ground else None
    else:
        expected = None if on_ground else (T.MISSION_TAKE_OFF if in_mission else T.OUTSIDE_MISSION)
    assert t is expected
    if t is not None and t is not T.OUTSIDE_MISSION:
        assert EVENTS[(phase, t)] in TRANSITIONS[phase]


def _own(islands, z_m: float, vu: float = 0.0, armed: bool = True, xy=(0.0, 0.0)) -> OwnTracker:
    geo = islands.geography
    ground = [(x, y, v.elevation_amsl_m - geo.frame.origin_alt_amsl_m)
              for (x, y), v in zip(geo.vertiport_xy_m, geo.vertiports.values(), strict=True)]  # fmt: skip
    o = OwnTracker(geo.frame, vertiports_m=np.array(ground))
    o.x_m, o.y_m, o.z_m, o.vu, o.armed = xy[0], xy[1], z_m, vu, armed
    return o


def test_airborne_judgement_without_extended_sys_state(islands) -> None:
    v2 = tuple(islands.geography.vertiport_xy_m[list(islands.geography.vertiports).index("V2")])
    assert _own(islands, 0.0).on_ground  # armed on the pad at V1
    assert not _own(islands, 8.0).on_ground  # 8 m up
    assert not _own(islands, 2.0, vu=2.5).on_ground  # climbing away
    assert _own(islands, 71.0, xy=v2).on_ground  # on the pad at V2, 71 m above V1
    assert not _own(islands, 100.0, xy=v2).on_ground
    assert _own(islands, 300.0, armed=False).on_ground  # disarmed is on the ground, whatever the height says


def test_extended_sys_state_wins_where_it_comes(islands) -> None:
    o = _own(islands, 300.0)
    m = mav()
    o.update(m.extended_sys_state_encode(0, M.MAV_LANDED_STATE_ON_GROUND))
    assert o.on_ground and o.state().on_ground
    o.update(m.extended_sys_state_encode(0, M.MAV_LANDED_STATE_IN_AIR))
    assert not o.on_ground
    o.update(m.extended_sys_state_encode(0, M.MAV_LANDED_STATE_UNDEFINED))  # says nothing: the fallback judges
    assert not o.on_ground and o.landed_state is None


# ---------------------------------------------------------------------------- mission conventions
def test_stack_mission_conventions(islands) -> None:
    route = route_mission(islands.geography, "route1")
    ap, vtol, px4 = (stack_mission(route, c) for c in ("ardupilot", "ardupilot_vtol", "px4"))
    assert ap[0].command == M.MAV_CMD_NAV_WAYPOINT and ap[0].alt_m == 0.0 and ap[1:] == route  # item 0: home
    assert vtol[1].command == M.MAV_CMD_NAV_VTOL_TAKEOFF and vtol[-1].command == M.MAV_CMD_NAV_VTOL_LAND
    assert px4[0] == route[0] and px4[0].command == M.MAV_CMD_NAV_TAKEOFF  # no home item, take-off first
    above, land = px4[-2:]  # the landing from above the destination, not descending along the last leg
    assert (above.command, above.lat_deg, above.alt_m) == (M.MAV_CMD_NAV_WAYPOINT, land.lat_deg, route[0].alt_m)
    assert px4[:-2] == route[:-1] and land == route[-1]
    assert ArduPilotHandler(mav(), islands.geography.frame, M.MAV_TYPE_VTOL_TILTROTOR).convention == "ardupilot_vtol"


# ---------------------------------------------------------------------------- intruders for a real flight
def test_follower_places_the_encounter_ahead_of_the_flight_as_it_goes(islands) -> None:
    geo = islands.geography
    scenario = load_scenario(SCENARIO_5, islands)
    f = FlightFollower(islands, scenario, "multicopter", seed=0)
    route = geo.routes["route1"].xy_m
    lat, lon, _ = geo.location_point("L1")
    lx, ly, _ = (float(v) for v in geo.frame.to_local(lat, lon, 0.0))
    speed = 18.5  # ArduCopter's quad, not the configuration's 30.6
    seg = np.diff(route, axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])
    t, placed_at = 0.0, None
    for k in range(20000):  # along the route polyline at 18.5 m/s
        t = 0.1 * k
        i = min(int(np.searchsorted(cum, speed * t, side="right")) - 1, len(seg) - 1)
        u = seg[i] / np.linalg.norm(seg[i])
        pos = np.array([*(route[i] + u * (speed * t - cum[i])), 304.8])
        f.step(t, pos, np.array([*(u * speed), 0.0]), airborne=True)
        if f.placed:
            placed_at = f.placed[0]
            break
    assert placed_at is not None and math.isnan(f.truth()[0][0]) is False
    enc = scenario.intruders[0].placement
    assert placed_at["eta_s"] <= enc.lead_s and placed_at["eta_s"] > enc.lead_s - 1.0  # appears at its lead time
    # it flies head-on towards L1 at its speed and gets there at the estimated meeting time
    p0, v = f.intruders.pos[0].copy(), f.intruders.vel[0].copy()
    assert np.linalg.norm(v[:2]) == pytest.approx(enc.speed_m_s)
    at_meet = p0[:2] + v[:2] * placed_at["eta_s"]
    assert np.hypot(at_meet[0] - lx, at_meet[1] - ly) < 1.0


def test_follower_shows_nothing_before_the_flight_and_repeats_with_its_seed(islands) -> None:
    scenario = load_scenario(SCENARIO_5, islands)
    runs = []
    for _ in range(2):
        f = FlightFollower(islands, scenario, "multicopter", seed=3)
        assert len(f.step(0.0, np.zeros(3), np.zeros(3), airborne=False)) == 0
        assert all(math.isnan(v) for v in f.truth()[0])  # not there yet: no CPA against it
        out = [len(f.step(0.1 * k, np.array([0.0, -20.0 * k, 304.8]), np.array([0.0, -200.0, 0.0]), True))
               for k in range(1, 50)]  # fmt: skip
        runs.append((out, f.placed))
    assert runs[0] == runs[1]


def test_streams_a_stack_floods_with_are_turned_off_first() -> None:
    s = StreamManager(mav(), (1, 1))
    s.unwanted = (M.MAVLINK_MSG_ID_HIGHRES_IMU, M.MAVLINK_MSG_ID_ODOMETRY)
    out = s.start(0.0)
    assert int(out[0].param1) == M.MAVLINK_MSG_ID_HIGHRES_IMU and out[0].param2 == -1  # off
    _, out = s.on_ack(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_RESULT_ACCEPTED, 0.1)
    assert int(out[0].param1) == M.MAVLINK_MSG_ID_ODOMETRY and out[0].param2 == -1
    _, out = s.on_ack(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_RESULT_DENIED, 0.2)
    assert interval_of(out[0]) == WANTED[0].msg_id and out[0].param2 > 0  # then what it needs
    assert s.stats["unwanted_off"] == 1 and s.stats["unwanted_refused"] == 1
