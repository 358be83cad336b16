"""The soak (issue 11): the real ``uamcas daemon`` over UDP for hours of accelerated autopilot time,
with a thousand tracks that come and go and an encounter every so often, its memory, counters and
outbox sampled throughout.

The autopilot is a stand-in (``StandIn``), not the built-in SITL: a soak measures the daemon over
a flight no mission of the islands is long enough for. It is an honest one for what the daemon
asks: it orbits the frame origin in AUTO (a 24-waypoint circle, which it also answers as its
mission), flies to the DO_REPOSITION target in GUIDED, acknowledges every command as ArduCopter does
(and sets the mode it is told), and sends what a stock telemetry port sends once asked: HEARTBEAT,
GLOBAL_POSITION_INT and ATTITUDE at 10 Hz, EXTENDED_SYS_STATE, SYS_STATUS and MISSION_CURRENT at
1 Hz, on its own clock running ``speedup`` times faster than the wall.

The sensor (``Churn``, component 156 of the same system, as an ADS-B receiver on the autopilot):
``tracks`` slots, each a drone or an unidentified track 11-25 km from the origin (never a threat to
an orbit of 5 km), slow (at most 5 m/s), reported at 1 Hz, living 60-600 s before its id expires and
a new id takes the slot; every ``encounter_every_s`` a head-on drone 4 km ahead of the vehicle,
passing 1,000 m to its side (inside the caution envelope, outside the warning one), reported at 10 Hz
until it is 400 s old.

``bench/bench_soak.py`` flies 10 hours and draws the curves; ``tests/test_soak.py`` flies the CI size.
"""

from __future__ import annotations

import json
import math
import socket
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from tqdm import tqdm

from sim_vehicles.emitter import ADSB_BATCH, adsb_payloads
from uamcas_mav.core.inputs import TrackBatch
from uamcas_mav.geo.frame import Frame
from uamcas_mav.islands import load_islands
from uamcas_mav.mavlink.batch import datagrams
from uamcas_mav.mavlink.codec import Codec
from uamcas_mav.mqtt.subscriber import Dedupe
from uamcas_mav.runner.processes import free_udp_port, kernel_drops, rss_mb, start_uamcas, stop

M = mavlink
VEHICLE = "soak"
ORBIT_M = 5000.0
CRUISE_M = 304.8  # above the frame origin
# the multicopter of Island 2 (configurations.toml): cruise, climb, descent, acceleration
CRUISE_M_S, CLIMB_M_S, DESCENT_M_S, ACCEL_M_S2 = 30.6, 2.5, 2.0, 2.0
ENCOUNTER_AHEAD_M, ENCOUNTER_SIDE_M, ENCOUNTER_M_S = 4000.0, 1000.0, 10.0
MISSION_POINTS = 24
TICK_S = 0.1  # the stand-in's step: own state at 10 Hz
#: wall seconds behind its schedule after which the stand-in's clock slips instead of catching up: a
#: catch-up would send seconds of autopilot time in one burst, which no autopilot does (and whose
#: track reports the daemon, stepping once per burst, would rightly find stale)
SLIP_S = 0.02


@dataclass(frozen=True)
class SoakPlan:
    hours: float = 10.0
    tracks: int = 1000
    speedup: float = 30.0
    track_rate_hz: float = 1.0
    life_s: tuple[float, float] = (60.0, 600.0)
    encounter_every_s: float = 600.0
    sample_every_s: float = 60.0  # sim time between samples of memory and counters
    warmup_s: float = 1800.0  # sim time before the memory baseline (the outbox's history fills, caches warm)
    seed: int = 1


@dataclass
class SoakResult:
    plan: SoakPlan
    samples: list[dict[str, Any]] = field(default_factory=list)  # per sample: t_s, wall_s, rss_mb, counters
    final: dict[str, Any] = field(default_factory=dict)  # the daemon's stats.json
    driver: dict[str, Any] = field(default_factory=dict)  # what the stand-in sent and saw, its clock's slips
    mqtt: dict[str, Any] = field(default_factory=dict)
    wall_s: float = 0.0

    def to_json(self) -> str:
        return json.dumps({**asdict(self), "plan": asdict(self.plan)}, indent=1)


class StandIn:
    """The autopilot (component 1) on one UDP socket, connected to the daemon's port."""

    def __init__(self, port: int, frame: Frame) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 << 20)
        self.sock.connect(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.frame = frame
        self.ap, self.sensor = Codec(1, 1), Codec(1, M.MAV_COMP_ID_ADSB)
        self.x, self.y, self.z = ORBIT_M, 0.0, CRUISE_M
        self.ve = self.vn = self.vu = 0.0
        self.mode = 3  # ArduCopter AUTO
        self.target: tuple[float, float, float] | None = None
        self.t_s = 0.0
        self.seq = 1
        self.counts: dict[str, int] = {"sent": 0, "send_blocked": 0, "guided": 0, "auto": 0, "commands": 0,
                                       "mission_items": 0, "ignored": 0}  # fmt: skip
        angles = np.linspace(0.0, 2 * math.pi, MISSION_POINTS, endpoint=False)
        self.mission = [(ORBIT_M * math.cos(a), ORBIT_M * math.sin(a)) for a in angles]
        self._rx = Codec(255, 0)

    def send(self, data: bytes) -> None:
        try:
            self.sock.send(data)
            self.counts["sent"] += 1
        except (BlockingIOError, ConnectionRefusedError):
            self.counts["send_blocked"] += 1

    def step(self, dt: float) -> None:
        """Toward the velocity its mode asks for, at the configuration's acceleration and vertical rates."""
        if self.mode == 4 and self.target is not None:  # GUIDED: to the target, braking to stop on it
            dx, dy, dz = self.target[0] - self.x, self.target[1] - self.y, self.target[2] - self.z
            d = math.hypot(dx, dy)
            v = min(CRUISE_M_S, math.sqrt(2.0 * ACCEL_M_S2 * d))
            want_e, want_n = (v * dx / d, v * dy / d) if d > 0.5 else (0.0, 0.0)
            want_u = max(-DESCENT_M_S, min(CLIMB_M_S, 0.5 * dz))
        elif self.mode == 4:
            want_e = want_n = want_u = 0.0
        else:  # AUTO: the orbit, counter-clockwise, back onto its radius and altitude
            r = math.hypot(self.x, self.y)
            ux, uy = self.x / r, self.y / r
            radial = max(-5.0, min(5.0, 0.05 * (ORBIT_M - r)))
            want_e, want_n = -uy * CRUISE_M_S + ux * radial, ux * CRUISE_M_S + uy * radial
            want_u = max(-DESCENT_M_S, min(CLIMB_M_S, 0.2 * (CRUISE_M - self.z)))
        de, dn = want_e - self.ve, want_n - self.vn
        dv = math.hypot(de, dn)
        k = min(1.0, ACCEL_M_S2 * dt / dv) if dv > 0 else 0.0
        self.ve += k * de
        self.vn += k * dn
        self.vu = want_u
        self.x += self.ve * dt
        self.y += self.vn * dt
        self.z += self.vu * dt
        self.t_s += dt

    def mission_seq(self) -> int:
        """The waypoint ahead on the orbit (items 1..24; item 0 is home)."""
        a = math.atan2(self.y, self.x) % (2 * math.pi)
        return 1 + (int(a / (2 * math.pi / MISSION_POINTS)) + 1) % MISSION_POINTS

    def telemetry(self, tick: int) -> None:
        lat, lon, alt = self.frame.point_to_geodetic(self.x, self.y, self.z)
        t_ms = round(self.t_s * 1000)
        hdg = math.atan2(self.ve, self.vn) % (2 * math.pi)
        a = self.ap.mav
        self.send(self.ap.encode(a.global_position_int_encode(
            t_ms, round(lat * 1e7), round(lon * 1e7), round(alt * 1000), round(self.z * 1000),
            round(self.vn * 100), round(self.ve * 100), round(-self.vu * 100), round(math.degrees(hdg) * 100) % 36000,
        )))  # fmt: skip
        self.send(self.ap.encode(a.attitude_encode(t_ms, 0.0, 0.0, hdg if hdg <= math.pi else hdg - 2 * math.pi,
                                                   0.0, 0.0, 0.0)))  # fmt: skip
        if tick % 10 == 0:
            base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_SAFETY_ARMED
            self.send(self.ap.encode(a.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                                                        self.mode, M.MAV_STATE_ACTIVE)))  # fmt: skip
            self.send(self.ap.encode(a.extended_sys_state_encode(0, M.MAV_LANDED_STATE_IN_AIR)))
            bit = M.MAV_SYS_STATUS_PREARM_CHECK
            self.send(self.ap.encode(a.sys_status_encode(bit, bit, bit, 200, 22000, -1, 100, 0, 0, 0, 0, 0, 0)))
            self.send(self.ap.encode(a.mission_current_encode(self.mission_seq(), MISSION_POINTS + 1)))

    def receive(self) -> None:
        while True:
            try:
                data = self.sock.recv(65536)
            except (BlockingIOError, ConnectionRefusedError):
                return
            for m in self._rx.decode(data):
                self._handle(m)

    def _ack(self, command: int) -> None:
        self.send(self.ap.encode(self.ap.mav.command_ack_encode(command, M.MAV_RESULT_ACCEPTED, 0, 0, 1, 196)))

    def _handle(self, m: Any) -> None:
        t = m.get_type()
        a = self.ap.mav
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            self.counts["commands"] += 1
            if m.command == M.MAV_CMD_DO_SET_MODE:
                self.mode = int(m.param2)
                self.counts["guided" if self.mode == 4 else "auto"] += 1
                if self.mode == 4:
                    self.target = None
            elif m.command == M.MAV_CMD_DO_REPOSITION:
                x, y, z = self.frame.point_to_local(m.x * 1e-7, m.y * 1e-7, float(m.z))
                self.target = (x, y, z)
                self.mode = 4
            self._ack(m.command)
        elif t == "MISSION_REQUEST_LIST":
            self.send(self.ap.encode(a.mission_count_encode(255, 196, MISSION_POINTS + 1, 0)))
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            seq = int(m.seq)
            x, y = (0.0, 0.0) if seq == 0 else self.mission[(seq - 1) % MISSION_POINTS]
            lat, lon, alt = self.frame.point_to_geodetic(x, y, CRUISE_M)
            self.counts["mission_items"] += 1
            self.send(self.ap.encode(a.mission_item_int_encode(
                255, 196, seq, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                round(lat * 1e7), round(lon * 1e7), alt,
            )))  # fmt: skip
        else:
            self.counts["ignored"] += 1  # PARAM_REQUEST_READ, COLLISION, STATUSTEXT, HEARTBEAT, MISSION_ACK

    def close(self) -> None:
        self.sock.close()


class Churn:
    """The sensor's tracks: background slots whose ids expire and are replaced, and the encounters."""

    def __init__(self, plan: SoakPlan, frame: Frame, sensor: Codec) -> None:
        self.plan, self.frame, self.sensor = plan, frame, sensor
        self.rng = np.random.default_rng(plan.seed)
        n = plan.tracks
        self.next_id = 0x100000
        self.id = np.zeros(n, np.int64)
        self.pos = np.zeros((3, n))
        self.vel = np.zeros((3, n))
        self.ends = np.zeros(n)
        self.code = np.zeros(n, np.int64)
        self.retired = 0
        self.born = 0
        self._spawn(np.arange(n), 0.0)
        self.encounter: tuple[int, np.ndarray, np.ndarray, float] | None = None  # id, pos, vel, ends
        self.encounters = 0

    def _spawn(self, slots: np.ndarray, t_s: float) -> None:
        k = slots.size
        r = self.rng.uniform(11_000.0, 25_000.0, k)
        a = self.rng.uniform(0.0, 2 * math.pi, k)
        self.pos[:, slots] = np.stack([r * np.cos(a), r * np.sin(a), CRUISE_M + self.rng.uniform(-150, 150, k)])
        speed, course = self.rng.uniform(0.0, 5.0, k), self.rng.uniform(0.0, 2 * math.pi, k)
        self.vel[:, slots] = np.stack([speed * np.sin(course), speed * np.cos(course), np.zeros(k)])
        self.ends[slots] = t_s + self.rng.uniform(*self.plan.life_s, k)
        self.code[slots] = self.rng.choice([0, 1], k)  # unidentified or a drone
        self.id[slots] = self.next_id + np.arange(k)
        self.next_id += k
        self.born += k

    def start_encounter(self, own: StandIn) -> None:
        if self.encounter is not None:  # the last one's id is no longer reported: retired
            self.retired += 1
        speed = math.hypot(own.ve, own.vn) or CRUISE_M_S
        ux, uy = own.ve / speed, own.vn / speed
        ahead, side = ENCOUNTER_AHEAD_M, ENCOUNTER_SIDE_M
        pos = np.array([own.x + ahead * ux - side * uy, own.y + ahead * uy + side * ux, own.z])
        vel = np.array([-ENCOUNTER_M_S * ux, -ENCOUNTER_M_S * uy, 0.0])
        self.encounter = (self.next_id, pos, vel, own.t_s + 400.0)
        self.next_id += 1
        self.encounters += 1
        self.born += 1

    def reports(self, tick: int, t_s: float) -> list[bytes]:
        """The datagrams of this tick's reports (each background track once a second, the encounter
        every tick), after moving every track and replacing the expired ones."""
        self.pos += self.vel * TICK_S
        due = np.flatnonzero(self.ends <= t_s)
        if due.size:
            self.retired += due.size
            self._spawn(due, t_s)
        every = max(1, round(1.0 / (self.plan.track_rate_hz * TICK_S)))
        slots = np.flatnonzero(np.arange(self.id.size) % every == tick % every)
        ids, pos, vel, code = self.id[slots], self.pos[:, slots], self.vel[:, slots], self.code[slots]
        if self.encounter is not None:
            eid, epos, evel, ends = self.encounter
            epos += evel * TICK_S
            if t_s >= ends:
                self.encounter = None
                self.retired += 1
            else:
                ids = np.append(ids, eid)
                pos = np.column_stack([pos, epos])
                vel = np.column_stack([vel, evel])
                code = np.append(code, 1)
        speed = np.hypot(vel[0], vel[1])
        fields = np.stack([np.full(ids.size, t_s), pos[0], pos[1], pos[2], speed, np.arctan2(vel[0], vel[1]), vel[2],
                           code.astype(float)])  # fmt: skip
        batch = TrackBatch.of_fields(ids, fields, None)
        blob, ends = ADSB_BATCH.encode(adsb_payloads(batch, self.frame), self.sensor.mav)
        return list(datagrams(blob, ends))


def run_soak(plan: SoakPlan, work: Path, mqtt_port: int | None = None, progress: bool = True) -> SoakResult:
    """Fly the plan; the daemon's log, status file, stats and outbox journal stay in ``work``."""
    from tests.mqtt_broker import Subscriber

    islands = load_islands()
    frame = islands.geography.frame
    port = free_udp_port()
    logs = work / "daemon"
    status = work / "status.json"
    args = ["daemon", "--master", f"udpin:127.0.0.1:{port}", "--config", "multicopter", "--log-dir", str(logs),
            "--status-file", str(status), "--vehicle-id", VEHICLE]  # fmt: skip
    sub = None
    if mqtt_port is not None:
        args += ["--mqtt", f"mqtt://127.0.0.1:{mqtt_port}"]
        sub = Subscriber(mqtt_port, f"uamcas/v1/{VEHICLE}/#")
    result = SoakResult(plan)
    with (work / "daemon.log").open("w") as fh:
        proc = start_uamcas(args, fh)
    own = StandIn(port, frame)
    churn = Churn(plan, frame, own.sensor)
    ticks = round(plan.hours * 3600.0 / TICK_S)
    per_sample = round(plan.sample_every_s / TICK_S)
    per_encounter = round(plan.encounter_every_s / TICK_S)
    wall_tick = TICK_S / plan.speedup
    slips: list[float] = []
    bar = tqdm(total=ticks, desc=f"soak, {plan.hours:g} h at {plan.speedup:g}x", unit="tick", disable=not progress,
               mininterval=2.0)  # fmt: skip
    try:
        time.sleep(1.5)  # the daemon's start-up (a HEARTBEAT before its socket is bound is lost, and sent again)
        t0 = time.perf_counter()
        for tick in range(ticks):
            ahead = t0 + tick * wall_tick - time.perf_counter()
            if ahead > 0:
                time.sleep(ahead)
            elif ahead < -SLIP_S:  # this process was held up (the machine): the clock slips, never rushes
                t0 -= ahead
                slips.append(round(-ahead, 3))
            own.receive()
            own.step(TICK_S)
            own.telemetry(tick)
            if tick and tick % per_encounter == per_encounter // 2:
                churn.start_encounter(own)
            for d in churn.reports(tick, own.t_s):
                own.send(d)
            if tick % per_sample == 0:
                result.samples.append(sample(proc.pid, port, status, own.t_s, time.perf_counter() - t0))
                if proc.poll() is not None:
                    raise RuntimeError(f"the daemon exited ({proc.returncode}); see {work}/daemon.log")
            if tick % 1000 == 0:
                bar.update(1000 if tick else 1)
        bar.close()
        result.wall_s = time.perf_counter() - t0
        time.sleep(2.0)  # the daemon's last second: the status file rewritten, MQTT drained
        result.samples.append(sample(proc.pid, port, status, own.t_s, time.perf_counter() - t0))
    finally:
        own.close()
        stop(proc)
        if sub is not None:
            time.sleep(1.0)
            sub.close()
    result.final = json.loads((logs / "stats.json").read_text())
    result.driver = {**own.counts, "tracks_born": churn.born, "tracks_retired": churn.retired,
                     "encounters": churn.encounters, "slips": len(slips), "slipped_s": round(sum(slips), 3),
                     "longest_slip_s": max(slips, default=0.0)}  # fmt: skip
    if sub is not None:
        result.mqtt = judge_mqtt(sub.received)
    return result


def sample(pid: int, port: int, status: Path, t_s: float, wall_s: float) -> dict[str, Any]:
    try:
        s = json.loads(status.read_text())
    except (OSError, ValueError):  # not written yet, or caught mid-rename
        s = {}
    return {"t_s": round(t_s, 1), "wall_s": round(wall_s, 2), "rss_mb": rss_mb(pid), "kernel_drops": kernel_drops(port),
            "status": s}  # fmt: skip


def judge_mqtt(received: list[tuple[str, bytes, bool]]) -> dict[str, Any]:
    """The QoS-1 events as an operations centre counts them: every seq once after ``Dedupe``, none missing."""
    d = Dedupe()
    seqs: list[int] = []
    kinds: dict[str, int] = {}
    for _topic, payload, retained in received:
        if retained:
            continue
        e = d.accept(payload)
        if e is None or e.get("seq") is None:
            continue
        seqs.append(int(e["seq"]))
        kinds[e["kind"]] = kinds.get(e["kind"], 0) + 1
    missing = sorted(set(range(1, max(seqs, default=0) + 1)) - set(seqs))
    return {"events": len(seqs), "last_seq": max(seqs, default=0), "missing": missing[:20], "n_missing": len(missing),
            "duplicates": d.duplicates, "kinds": kinds}  # fmt: skip


EXPECTED_DROPS = ("expired", "duplicate", "suspect_burst", "suspect_confirmed", "suspect_inside_warning")


def unexpected_drops(r: SoakResult) -> list[tuple[float, dict[str, int]]]:
    """(autopilot time, the drops) of each sample after the warm-up in which reports were dropped for
    another reason than the expected ones (``findings``), with what the sample added."""
    out, last = [], None
    for s in r.samples:
        drops = s["status"].get("counters", {}).get("track_inputs")
        if drops is None:
            continue
        if last is not None and s["t_s"] >= r.plan.warmup_s:
            new = {k: v - last.get(k, 0) for k, v in drops.items() if k not in EXPECTED_DROPS and v > last.get(k, 0)}
            if new:
                out.append((s["t_s"], new))
        last = drops
    return out


def findings(r: SoakResult) -> list[str]:
    """What a soak must show (the issue's criteria), each broken one as a sentence; empty: passed."""
    out: list[str] = []
    plan = r.plan
    after = [s for s in r.samples if s["t_s"] >= plan.warmup_s and math.isfinite(s["rss_mb"])]
    if len(after) < 2:
        return [f"only {len(after)} samples after the warm-up"]
    base = after[0]["rss_mb"]
    growth = max(s["rss_mb"] for s in after) - base
    if growth > 10.0:
        out.append(f"resident memory grew {growth:.1f} MB after the warm-up (from {base:.1f} MB; at most 10)")
    f = r.final
    link = f["link"]
    for name in ("handler_errors", "kernel_drops"):
        if link.get(name):
            out.append(f"link {name}: {link[name]}")
    if sum(f["codec"].values()):
        out.append(f"codec errors: {f['codec']}")
    # expected: expiries, the suspects of a burst of new ids, and an encounter's 10 Hz reports twice in a
    # burst the daemon read at once (the newest kept). Any other drop is a drift if it recurs: in more than
    # 1 % of the samples after the warm-up (an isolated episode is a stall of the machine, counted).
    episodes = unexpected_drops(r)
    if len(episodes) > 0.01 * len(after):
        out.append(f"track reports dropped in {len(episodes)} of {len(after)} samples after the warm-up: "
                   f"{episodes[:5]}")  # fmt: skip
    # every retired id expired in the daemon (those retired in the last 3 s may not have yet)
    expired, retired = f["track_inputs"]["expired"], r.driver["tracks_retired"]
    if not retired - 40 <= expired <= retired:
        out.append(f"{expired} tracks expired in the daemon, {retired} retired by the sensor")
    lives = [s["status"].get("counters", {}).get("tracks_live") for s in after if s["status"]]
    # a retired id lives on in the daemon for the 3 s of its maximum age beside its slot's new one
    lo, hi = plan.tracks, plan.tracks + 40
    if any(n is None or not lo <= n <= hi for n in lives):
        out.append(f"live tracks out of [{lo}, {hi}]: {sorted(set(map(str, lives)))[:10]}")
    pending = [s["status"].get("counters", {}).get("outbox_pending", 0) for s in after if s["status"]]
    if pending and max(pending) > 50:
        out.append(f"the MQTT outbox held up to {max(pending)} events")
    d = r.driver
    if d["guided"] < d["encounters"] or d["auto"] < d["encounters"] - 1:
        out.append(f"{d['encounters']} encounters, {d['guided']} GUIDED and {d['auto']} AUTO commanded")
    if r.mqtt and (r.mqtt["n_missing"] or r.mqtt["duplicates"]):
        out.append(f"MQTT: {r.mqtt['n_missing']} events missing, {r.mqtt['duplicates']} duplicates")
    achieved = plan.hours * 3600.0 / r.wall_s if r.wall_s else 0.0
    if achieved < 0.8 * plan.speedup:
        out.append(f"the stand-in kept {achieved:.0f}x of the {plan.speedup:g}x asked (the machine too busy)")
    return out


def plot(r: SoakResult, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = [x for x in r.samples if x["status"]]
    h = np.array([x["t_s"] for x in s]) / 3600.0
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ax[0].plot(h, [x["rss_mb"] for x in s], color="tab:blue")
    ax[0].axvline(r.plan.warmup_s / 3600.0, color="grey", ls=":", label="end of warm-up")
    ax[0].set_ylabel("daemon RSS (MB)")
    ax[0].legend(loc="lower right")
    c = [x["status"].get("counters", {}) for x in s]
    ax[1].plot(h, [x.get("tracks_live", np.nan) for x in c], label="live tracks")
    ax[1].set_ylabel("live tracks")
    ax2 = ax[1].twinx()
    ax2.plot(h, [x.get("track_inputs", {}).get("expired", np.nan) for x in c], color="tab:orange", label="expired")
    ax2.set_ylabel("tracks expired (cumulative)", color="tab:orange")
    ax[2].plot(h, [x.get("outbox_pending", np.nan) for x in c], label="outbox pending")
    ax[2].plot(h, [x.get("mqtt", {}).get("delivered", np.nan) / 100.0 for x in c], label="delivered / 100")
    ax[2].set_ylabel("MQTT events")
    ax[2].set_xlabel("autopilot time (h)")
    ax[2].legend(loc="upper left")
    fig.suptitle(f"soak: {r.plan.tracks} churning tracks, {r.plan.hours:g} h at {r.plan.speedup:g}x, "
                 f"{r.driver.get('encounters', 0)} encounters")  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
