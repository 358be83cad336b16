"""The daemon's sans-IO parts on their own: flight-stack handlers, command confirmation, the
pilot hand-over, the link watch; and the stream links (TCP, serial over a real pty)."""

from __future__ import annotations

import asyncio
import gc
import math
import os
import tty

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.core.outputs import DivertTo, Hover, ResumeRoute, TurnTo
from uamcas_mav.daemon.app import Daemon
from uamcas_mav.daemon.authority import STALE_HEARTBEATS, Authority
from uamcas_mav.daemon.confirm import MAX_ATTEMPTS, CommandTracker
from uamcas_mav.daemon.inputs import FEW_TO_CONVERT, OwnTracker, TrackCollector
from uamcas_mav.daemon.link_watch import LinkWatch
from uamcas_mav.daemon.pauses import GcPauses
from uamcas_mav.daemon.stacks import ArduPilotHandler, Px4Handler, handler_for
from uamcas_mav.daemon.stacks.px4 import MISSION, OFFBOARD, px4_mode
from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mavlink.endpoint import parse_endpoint
from uamcas_mav.mavlink.link import open_link
from uamcas_mav.mavlink.statustext import reassemble, statustext_chunks

M = mavlink


@pytest.fixture
def own(islands) -> OwnTracker:
    o = OwnTracker(islands.geography.frame)
    o.x_m, o.y_m, o.z_m, o.ve, o.vn, o.vu, o.heading_rad = 1000.0, -2000.0, 304.8, 0.0, 40.0, 0.0, 0.0
    o.mission_seq = 4
    return o


def roundtrip(msg):
    codec = Codec(1, 196)
    return Codec(255, 0).decode(codec.encode(msg))[0]


def test_ardupilot_mode_numbers_follow_the_vehicle_type(islands) -> None:
    mav = Codec(1, 196).mav
    copter = ArduPilotHandler(mav, islands.geography.frame, M.MAV_TYPE_DODECAROTOR)
    plane = ArduPilotHandler(mav, islands.geography.frame, M.MAV_TYPE_VTOL_TILTROTOR)
    assert (copter.guided, copter.auto, copter.land) == (4, 3, 9)
    assert (plane.guided, plane.auto, plane.land) == (15, 10, 20)
    assert copter.is_own_avoidance(19) and plane.is_own_avoidance(14)
    assert copter.mode_name(5) == "LOITER" and plane.mode_name(19) == "QLOITER"
    hb = mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 0)
    assert isinstance(handler_for(hb, mav, islands.geography.frame, 2.0), Px4Handler)


def test_ardupilot_hover_targets_the_stopping_point(islands, own) -> None:
    h = ArduPilotHandler(Codec(1, 196).mav, islands.geography.frame, M.MAV_TYPE_DODECAROTOR, decel_m_s2=2.0)
    mode, repo = (roundtrip(c.msg) for c in h.commands(Hover(0.0, 1, "t"), own))
    assert mode.command == M.MAV_CMD_DO_SET_MODE and int(mode.param2) == 4
    assert repo.command == M.MAV_CMD_DO_REPOSITION
    x, y, _ = islands.geography.frame.to_local(repo.x * 1e-7, repo.y * 1e-7, 0.0)
    assert float(x) == pytest.approx(1000.0, abs=1.0) and float(y) == pytest.approx(-2000.0 + 400.0, abs=1.0)


def test_px4_offboard_streams_a_setpoint_before_switching(islands, own) -> None:
    h = Px4Handler(Codec(1, 196).mav, islands.geography.frame)
    cmds = h.commands(TurnTo(0.0, 1, "t", math.radians(90), "right"), own)
    first, mode = (roundtrip(c.msg) for c in cmds)
    assert first.get_type() == "SET_POSITION_TARGET_GLOBAL_INT" and cmds[0].command < 0  # no ACK for a setpoint
    assert mode.command == M.MAV_CMD_DO_SET_MODE and (int(mode.param2), int(mode.param3)) == (6, 0)
    assert cmds[1].mode == OFFBOARD and h.mode_name(OFFBOARD) == "OFFBOARD"
    assert [m.get_type() for m in h.periodic(own)] == ["SET_POSITION_TARGET_GLOBAL_INT"]
    resume = [roundtrip(c.msg) for c in h.commands(ResumeRoute(0.0, None, "clear"), own)]
    # PX4 answers DO_SET_MISSION_CURRENT UNSUPPORTED: the resume is AUTO.MISSION alone (it continues its item)
    assert [r.command for r in resume] == [M.MAV_CMD_DO_SET_MODE]
    assert (int(resume[0].param2), int(resume[0].param3)) == (4, 4) and h.mode_name(MISSION) == "MISSION"
    assert h.periodic(own) == []  # back on the mission: the stream stops


def test_confirmation_retries_then_escalates_and_reports_execution(islands, own) -> None:
    h = ArduPilotHandler(Codec(1, 196).mav, islands.geography.frame, M.MAV_TYPE_DODECAROTOR)
    t = CommandTracker()
    d = DivertTo(0.0, 1, "e", "V3", 48.3, 11.6)
    assert len(t.submit("DivertTo V3", h.commands(d, own), 0.0, 1, d)) == 2
    assert t.on_ack(M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_ACCEPTED, 0.1) is None  # one of two
    done = t.on_ack(M.MAV_CMD_DO_REPOSITION, M.MAV_RESULT_ACCEPTED, 0.2)
    assert done.executed and done.mode == 4 and done.item is d
    t.submit("Hover", h.commands(Hover(1.0, 1, "t"), own), 1.0, 1)
    out = None
    now = 1.0
    for _ in range(MAX_ATTEMPTS):
        out = t.on_ack(M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_DENIED, now)
        now += 0.6
        _, failure = t.poll(now)
        out = out or failure
    assert out is not None and not out.executed and "DENIED after 3 attempts" in out.detail
    assert t.stats["escalated"] == 1 and t.stats["rejected_DENIED"] == 3
    t.submit("Hover", h.commands(Hover(9.0, 1, "t"), own), 9.0, 1)  # never answered
    sent = [t.poll(9.0 + k)[0] for k in range(1, 4)]
    assert [len(s) for s in sent[:2]] == [2, 2] and t.stats["ack_timeout"] >= 2 and not t.busy


def test_authority_hands_over_on_a_foreign_mode(islands) -> None:
    h = ArduPilotHandler(Codec(1, 196).mav, islands.geography.frame, M.MAV_TYPE_DODECAROTOR)
    a = Authority(h)
    assert a.observe(3, airborne=True) is None  # the mission
    a.requested(h.land_here())
    assert a.observe(9, airborne=True) is None  # the daemon's own LAND, before its ACK
    a.executed(9)
    took = a.observe(5, airborne=True)  # LOITER: the pilot
    assert took is not None and not took.commanding and "LOITER" in took.reason and not a.may_command
    assert a.observe(4, airborne=True) is None and not a.may_command
    back = a.observe(3, airborne=True)
    assert back is not None and back.commanding and a.may_command
    assert a.observe(19, airborne=True).reason.startswith("autopilot flies its own avoidance (AVOID_ADSB)")


def test_authority_waits_out_heartbeats_sent_before_a_confirmed_switch(islands) -> None:
    """PX4 ACKs DO_SET_MODE before its HEARTBEAT shows the new mode: one HEARTBEAT in MISSION arrives
    after the ACK of OFFBOARD. It is not the pilot; the old mode persisting after it is."""
    h = Px4Handler(Codec(1, 196).mav, islands.geography.frame)
    for late in range(STALE_HEARTBEATS + 2):
        a = Authority(h)
        assert a.observe(MISSION, airborne=True) is None
        a.executed(OFFBOARD)
        took = [a.observe(MISSION, airborne=True) for _ in range(late)]
        if late <= STALE_HEARTBEATS:
            assert took == [None] * late and a.may_command
            assert a.observe(OFFBOARD, airborne=True) is None and a.may_command
            back = a.observe(MISSION, airborne=True)  # once OFFBOARD showed, MISSION again is someone's switch
        else:
            back = took[-1]  # still MISSION after every HEARTBEAT that can be in flight: switched back
            assert took[:-1] == [None] * STALE_HEARTBEATS
        assert back is not None and not back.commanding and "MISSION" in back.reason and not a.may_command
    a = Authority(h)
    a.observe(MISSION, airborne=True)
    a.executed(OFFBOARD)
    assert a.observe(MISSION, airborne=True) is None and a.may_command  # the PX4 SIH case
    assert a.observe(px4_mode(mavutil.PX4_CUSTOM_MAIN_MODE_POSCTL), airborne=True) is not None  # never stale


def test_link_watch() -> None:
    w = LinkWatch()
    assert not w.poll(0.0)
    w.heard(0.0)
    assert not w.poll(2.9) and w.poll(3.1) and not w.poll(5.0) and not w.up
    assert w.heard(6.0) == pytest.approx(6.0) and w.up and w.losses == 1


async def _exchange(url: str, peer_reader, peer_write) -> list:
    """Open the daemon's stream link on ``url``; the peer sends a heartbeat and reads one back."""
    got: list = []
    ap = Codec(1, 1)
    hb = ap.encode(ap.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 4))
    link = open_link(parse_endpoint(url), Codec(1, 196), lambda m, _l: got.append(m), "master")
    async with link:
        for _ in range(100):
            if link.stats["connects"]:
                break
            await asyncio.sleep(0.02)
        peer_write(hb[:7])  # a frame split across two reads: stream framing must join it
        await asyncio.sleep(0.05)
        peer_write(hb[7:])
        link.send(Codec(1, 196).mav.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 4))
        back = await peer_reader()
        for _ in range(50):
            if got:
                break
            await asyncio.sleep(0.02)
    parsed = Codec(255, 0).decode_stream(back)
    return [got, parsed]


@pytest.mark.asyncio
async def test_tcp_link_to_an_autopilot_server() -> None:
    conns: list = []
    server = await asyncio.start_server(lambda r, w: conns.append((r, w)), "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]

    async def read() -> bytes:
        return await conns[0][0].read(280)

    try:
        got, back = await _exchange(f"tcp:127.0.0.1:{port}", read, lambda b: conns[0][1].write(b))
    finally:
        server.close()
    assert [m.get_type() for m in got] == ["HEARTBEAT"] and got[0].custom_mode == 4
    assert back[0].get_type() == "HEARTBEAT" and back[0].get_srcComponent() == 196


@pytest.mark.asyncio
async def test_serial_link_over_a_pty() -> None:
    master_fd, slave_fd = os.openpty()
    tty.setraw(master_fd)
    device = os.ttyname(slave_fd)
    loop = asyncio.get_running_loop()

    async def read() -> bytes:
        return await loop.run_in_executor(None, os.read, master_fd, 280)

    try:
        got, back = await _exchange(f"{device},115200", read, lambda b: os.write(master_fd, b))
    finally:
        os.close(master_fd)
        os.close(slave_fd)
    assert [m.get_type() for m in got] == ["HEARTBEAT"]
    assert back[0].get_type() == "HEARTBEAT" and back[0].get_srcComponent() == 196


def test_mode_names_match_pymavlink() -> None:
    assert mavutil.mode_mapping_bynumber(M.MAV_TYPE_DODECAROTOR)[4] == "GUIDED"


def test_ardupilot_resume_never_sends_the_vehicle_back_to_the_take_off(islands, own) -> None:
    h = ArduPilotHandler(Codec(1, 196).mav, islands.geography.frame, M.MAV_TYPE_DODECAROTOR)
    resume = [roundtrip(c.msg) for c in h.commands(ResumeRoute(0.0, None, "clear"), own)]
    assert [r.command for r in resume] == [M.MAV_CMD_DO_SET_MISSION_CURRENT, M.MAV_CMD_DO_SET_MODE]
    assert resume[0].param1 == 4  # the item that was active
    for seq in (-1, 0, 1):  # unknown (no MISSION_CURRENT yet), home, the take-off: AUTO alone
        own.mission_seq = seq
        assert [roundtrip(c.msg).command for c in h.commands(ResumeRoute(0.0, None, "clear"), own)] == [
            M.MAV_CMD_DO_SET_MODE
        ]


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=400))
def test_a_long_statustext_goes_out_in_chunks_that_put_it_back_together(text) -> None:
    """Up to 50 bytes: one STATUSTEXT; longer: chunks of at most 50 bytes cut between characters, the
    last shorter than 50 (an empty one after a full one), which put together give the text."""
    chunks = statustext_chunks(text)
    assert all(len(c) <= 50 for c in chunks)
    assert b"".join(chunks) == text.encode()
    for c in chunks:
        c.decode()  # raises if a character was cut in two
    assert (len(chunks) == 1) == (len(text.encode()) <= 50)
    if len(chunks) > 1:
        assert len(chunks[-1]) < 50 and reassemble(list(enumerate(chunks))) == text


def test_the_daemon_sends_a_long_alert_whole(islands) -> None:
    d = Daemon(islands, "multicopter", parse_endpoint("udpin:127.0.0.1:9"))
    text = "UAM-CAS: DescendAndHover to 218.8 m above V1 (666.8 m AMSL) -- drone head-on, rows 5/6/11/12/13"
    d.out.statustext(M.MAV_SEVERITY_WARNING, text)
    d.out.statustext(M.MAV_SEVERITY_INFO, "UAM-CAS: short")
    d.out.statustext(M.MAV_SEVERITY_WARNING, text)
    codec, rx = Codec(1, 196), Codec(255, 0)
    msgs = rx.decode(b"".join(codec.encode(m) for m in d.out.outbox))
    assert [m.get_type() for m in msgs] == ["STATUSTEXT"] * 5
    first, short, second = msgs[:2], msgs[2], msgs[3:]
    assert short.id == 0 and short.text == "UAM-CAS: short"
    assert {m.id for m in first} == {1} and {m.id for m in second} == {2}  # one id per message
    for part in (first, second):
        assert [m.chunk_seq for m in part] == [0, 1]
        assert reassemble([(m.chunk_seq, m.text.encode()) for m in part]) == text


def test_a_mission_upload_over_a_lossy_link_repeats_the_step_it_is_at(islands) -> None:
    """No answer to an item: the item again (not the whole upload), and each step that goes through
    has its retries afresh; the autopilot simulated losing the first two answers to every item."""
    from uamcas_mav.daemon.mission_client import MAX_RETRIES, RETRY_S, MissionClient
    from uamcas_mav.mavlink.route_mission import route_mission

    items = route_mission(islands.geography, "route1")
    mav = Codec(1, 196).mav
    client = MissionClient(mav)
    t = 0.0
    assert client.upload(items, t)[0].get_type() == "MISSION_COUNT"
    ap = Codec(1, 1).mav
    for seq in range(len(items)):
        (item,), _ = client.handle(ap.mission_request_int_encode(1, 196, seq, 0), t)
        assert item.get_type() == "MISSION_ITEM_INT" and item.seq == seq
        for _ in range(2):  # lost twice: sent again each time, the same item
            t += RETRY_S
            (again,), note = client.poll(t)
            assert note is None and again.seq == seq
    assert client.stats["retries"] == 2 * len(items) > MAX_RETRIES  # more than one step's worth in all
    _, done = client.handle(ap.mission_ack_encode(1, 196, mavlink.MAV_MISSION_ACCEPTED, 0), t)
    assert done == "uploaded" and client.items == items


def test_the_autopilot_clock_takes_a_reboot_but_not_a_forged_jump() -> None:
    from uamcas_mav.daemon.clock import MAX_RATE, AutopilotClock

    c = AutopilotClock()
    assert c.observe(100.0, wall_s=0.0) == "ok"
    assert c.observe(100.0 + MAX_RATE * 0.1, wall_s=0.1) == "ok"  # a SITL at its fastest
    assert c.observe(2_247_811.7, wall_s=0.2) == "implausible"  # 26 days on in 0.1 s of wall time
    assert c.observe(440_103.6, wall_s=0.3) == "implausible"  # back, but to no time a reboot starts at
    assert c.observe(float("nan"), wall_s=0.3) == "implausible" and c.t_s == 200.0 and c.implausible == 3
    assert c.reboots == 0
    assert c.observe(0.0, wall_s=4.0) == "implausible"  # one stamp at 0 ...
    assert c.observe(200.1, wall_s=4.1) == "ok"  # ... and the old clock goes on: no reboot
    assert c.observe(0.0, wall_s=4.2) == "implausible" and c.observe(0.0, wall_s=4.3) == "implausible"  # no later
    assert c.observe(200.5, wall_s=4.4) == "ok"
    assert c.observe(3.0, wall_s=5.0) == "implausible"  # a genuine reboot's first stamp ...
    assert c.observe(3.2, wall_s=5.2) == "rebooted" and c.t_s == 3.2 and c.reboots == 1  # ... and its second
    assert c.observe(4.0, wall_s=6.0) == "ok" and c.t_s == 4.0


_report = st.tuples(
    st.integers(0, 2**24 - 1),  # ICAO address
    st.floats(-1e6, 1e6, allow_nan=False),  # observed at (s)
    st.integers(-900_000_000, 900_000_000),  # lat, 1e-7 deg
    st.integers(-1_800_000_000, 1_800_000_000),  # lon
    st.integers(-1_000_000, 20_000_000),  # altitude, mm
    st.integers(0, 65535),  # cm/s
    st.integers(0, 36000),  # heading, cdeg
    st.integers(-32768, 32767),  # cm/s
    st.integers(0, 2),  # class code
)


@settings(max_examples=300, deadline=None)
@given(st.lists(_report, min_size=1, max_size=FEW_TO_CONVERT))
def test_a_few_reports_convert_bit_for_bit_as_a_batch_does(islands, rows) -> None:
    """The point-by-point conversion of a burst's few reports gives the batch conversion's numbers exactly
    (the engine's decisions must not depend on how many reports a burst happened to hold)."""
    c = TrackCollector(islands.geography.frame)
    ids_few, few = c.fields_of_few(rows)
    ids_many, many = c.fields_of_many(rows)
    assert np.array_equal(ids_few, ids_many) and ids_few.dtype == ids_many.dtype
    assert few.shape == many.shape and few.flags.c_contiguous
    assert np.array_equal(few, many, equal_nan=True), np.argwhere(few != many)


def test_the_collector_s_pauses_are_counted_by_generation_and_timed() -> None:
    pauses = GcPauses()
    pauses.install()
    try:
        junk = [[i] for i in range(200_000)]  # something to walk
        gc.collect(1)
        gc.collect()
        del junk
    finally:
        pauses.remove()
    assert pauses.counts["gen1"] >= 1 and pauses.counts["gen2"] >= 1
    assert 0 < pauses.max_ms <= pauses.total_ms
    seen = dict(pauses.counts)
    gc.collect()  # removed: no longer counted
    assert dict(pauses.counts) == seen
    assert pauses.report()["max_ms"] == round(pauses.max_ms, 3)


def test_the_impostor_guard_alerts_once_an_address_a_minute_and_a_few_in_all() -> None:
    from uamcas_mav.daemon.impostors import FOREIGN_LOOKS_PER_S, IMPOSTOR_ALERTS_PER_MIN, ImpostorGuard

    fake = Codec(1, 1)
    hb = fake.encode(fake.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 4))
    gcs = Codec(255, 190)
    other = gcs.encode(gcs.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4))
    g = ImpostorGuard()
    first = g.look(hb, ("127.0.0.1", 5000), 0.0, 1)
    assert first.alerts == ("another HEARTBEAT as the autopilot 1:1 from 127.0.0.1:5000: ignored",)
    assert g.look(hb, ("127.0.0.1", 5000), 0.5, 1).alerts == ()  # the same address, within the minute
    assert g.look(other, ("127.0.0.1", 5001), 0.6, 1).alerts == ()  # a ground station is no impostor
    assert g.look(hb, ("127.0.0.1", 5000), 0.7, 2).alerts == ()  # another system's autopilot: not ours
    looked = [g.look(hb, ("127.0.0.1", 6000 + k), 2.0 + k, 1) for k in range(12)]  # a spoofer's new ports
    said = [x for x in looked if x.alerts]
    assert len(said) == IMPOSTOR_ALERTS_PER_MIN - 1 and sum(x.began_holding for x in looked) == 1
    assert g.stats["impostor_alerts_held"] == 12 - (IMPOSTOR_ALERTS_PER_MIN - 1)
    later = g.look(hb, ("127.0.0.1", 7000), 120.0, 1)  # the minute past: the next alert names the held
    assert later.alerts == ("another HEARTBEAT as the autopilot 1:1 from 127.0.0.1:7000: ignored "
                            "(10 other address(es) since the last alert)",)  # fmt: skip
    flood = ImpostorGuard()
    for _ in range(FOREIGN_LOOKS_PER_S + 5):
        flood.look(other, ("127.0.0.1", 5001), 10.0, 1)
    assert flood.stats["foreign_not_examined"] == 5
