"""CAS daemon benchmarks (issue 4), against the real ``uamcas daemon`` process over UDP.

The bench plays the autopilot and the sensor: HEARTBEAT (ArduCopter, armed, AUTO), own state
at 10 Hz in cruise, and N background tracks at 10 Hz each (far off, no threat), in real time.

1. Latency: a trusted track (observed for longer than the 3 s DETECT window, 80 m outside the caution
   envelope) is moved 100 m, inside it, by one ADSB_VEHICLE (within what the jump gate lets a track
   move in 0.1 s: 1.5 x 25 m/s x 0.1 s + 150 m); the time from sending that datagram to
   receiving the daemon's first guided command (DO_SET_MODE GUIDED), measured twice:
   - *on the wire*: the system clock read just before the trigger's ``send`` and the kernel's
     receive time stamp of the command's datagram on this socket (SO_TIMESTAMPNS): the daemon's
     latency alone, loopback included;
   - *in the bench* (the figure of earlier sessions): ``perf_counter`` before the trigger is encoded
     and when this process's receiving thread has the command, which adds the bench's own encoding
     and the wake-up of its thread (0.1-0.3 ms on this VM).
   The bench ACKs the commands, moves the track out, ACKs the
   resume and repeats. To make a trial take ~2 s instead of ~20 s, the daemon runs with a copy of
   the islands in which the de-escalation holds (clear_hold_s, recovery_s) are 0.5 s; the path
   from datagram to command is the same code.
2. Ingest: ADSB_VEHICLE sent as fast as the bench can (about 30,000/s), for 4 s; the rate is
   datagrams handled per CPU second of the daemon (utime + stime from /proc), and the kernel's
   drop counter for its socket says whether it kept up in wall time too.
3. Resident memory (VmRSS) of the daemon with 1,000 live tracks.
4. ``--signed``: the ingest paced at 60,000 ADSB_VEHICLE/s into a daemon started with ``--signing-key``
   and ``--require-signing``, every frame signed (fresh ones: a frame sent twice is a replay), and the
   daemon's count of the frames whose signature it verified.

Run: .venv/bin/python bench/bench_daemon.py [--trials 20] [--tracks 10 1000] [--no-ingest] [--busy-wait] [--slices N]

``--busy-wait``: the daemon started with ``--busy-wait`` (free-running, it polls its link for 250 ms after
each datagram, which with 1,000 tracks at 10 Hz keeps it polling: a processor of its own).

``--slices N``: the background's reports of a tick sent in N slices (10 by default; 1,000 with 1,000
tracks: one datagram at a time, as a receiver that forwards each report sends them).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import socket
import struct
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from tqdm import tqdm

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.common import Deadline, machine  # noqa: E402
from uamcas_mav.islands import load_islands  # noqa: E402
from uamcas_mav.mavlink.codec import Codec  # noqa: E402
from uamcas_mav.runner.processes import free_udp_port, kernel_drops, rss_mb, start_uamcas, stop  # noqa: E402

M = mavlink
DATA = ROOT / "uamcas_mav/data"
FLAGS = (
    M.ADSB_FLAGS_VALID_COORDS | M.ADSB_FLAGS_VALID_ALTITUDE | M.ADSB_FLAGS_VALID_HEADING | M.ADSB_FLAGS_VALID_VELOCITY
)
CRUISE_ALT_M = 304.8
#: Linux's SO_TIMESTAMPNS (asm-generic/socket.h; the socket module does not name it): each datagram
#: received carries the kernel's receive time, a struct timespec on CLOCK_REALTIME
SO_TIMESTAMPNS = 35
_TIMESPEC = struct.Struct("@qq")


def kernel_stamp_ns(ancillary: list[tuple[int, int, bytes]]) -> int:
    """The kernel's receive time of a datagram (SO_TIMESTAMPNS), in ns; 0 when it gave none."""
    for level, kind, data in ancillary:
        if (level, kind) == (socket.SOL_SOCKET, SO_TIMESTAMPNS):
            sec, nsec = _TIMESPEC.unpack(data[: _TIMESPEC.size])
            return sec * 1_000_000_000 + nsec
    return 0


class FakeAutopilot:
    """System 1: autopilot (component 1) and sensor (component 156) on one UDP socket."""

    def __init__(self, port: int, origin: tuple[float, float, float]) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 << 20)
        self.sock.connect(("127.0.0.1", port))
        self.ap, self.sensor = Codec(1, 1), Codec(1, 156)
        self.lat, self.lon, alt0 = origin
        self.alt_mm = round((alt0 + CRUISE_ALT_M) * 1000)
        self.t_ms = 0
        self.mode = 3  # ArduCopter AUTO; DO_SET_MODE changes it, HEARTBEAT reports it
        #: (perf_counter when the receiving thread had it, the kernel's receive time in ns, message)
        self.commands: list[tuple[float, int, object]] = []
        self._stop = False
        self._rx = threading.Thread(target=self._receive, daemon=True)
        self._rx.start()

    def _receive(self) -> None:
        self.sock.settimeout(0.2)
        self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        codec = Codec(255, 0)
        while not self._stop:
            try:
                data, anc, _, _ = self.sock.recvmsg(65536, 64)
            except (TimeoutError, ConnectionRefusedError):
                continue
            now = time.perf_counter()
            wire_ns = kernel_stamp_ns(anc)
            for m in codec.decode(data):
                if m.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
                    if m.command == M.MAV_CMD_DO_SET_MODE:
                        self.mode = int(m.param2)
                    self.commands.append((now, wire_ns, m))

    def send(self, data: bytes) -> None:
        with contextlib.suppress(BlockingIOError, ConnectionRefusedError):  # flooding: the bench's own buffer
            self.sock.send(data)

    def heartbeat(self) -> None:
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_SAFETY_ARMED
        hb = self.ap.mav.heartbeat_encode(M.MAV_TYPE_DODECAROTOR, 3, base, self.mode, M.MAV_STATE_ACTIVE)
        self.send(self.ap.encode(hb))
        self.send(self.ap.encode(self.ap.mav.extended_sys_state_encode(0, M.MAV_LANDED_STATE_IN_AIR)))

    def position(self) -> None:
        """Cruising north at 30 m/s in AUTO, stopped in GUIDED (a hover: the daemon judges a hover clear
        only once the vehicle has stopped). The position is held: only the clock and velocity matter."""
        vn = 0 if self.mode == 4 else 3000
        msg = self.ap.mav.global_position_int_encode(
            self.t_ms, round(self.lat * 1e7), round(self.lon * 1e7), self.alt_mm, 304800, vn, 0, 0, 0
        )
        self.send(self.ap.encode(msg))

    def track(self, icao: int, north_m: float, east_m: float) -> bytes:
        lat = self.lat + north_m / 111_200.0
        lon = self.lon + east_m / (111_200.0 * math.cos(math.radians(self.lat)))
        msg = self.sensor.mav.adsb_vehicle_encode(
            icao, round(lat * 1e7), round(lon * 1e7), M.ADSB_ALTITUDE_TYPE_GEOMETRIC, self.alt_mm, 0, 0, 0,
            b"DRN%05d" % (icao % 100000), M.ADSB_EMITTER_TYPE_UAV, 0, FLAGS, 0,
        )  # fmt: skip
        return self.sensor.encode(msg)

    def ack(self, command: int) -> None:
        self.send(self.ap.encode(self.ap.mav.command_ack_encode(command, M.MAV_RESULT_ACCEPTED, 0, 0, 1, 196)))

    def close(self) -> None:
        self._stop = True
        self._rx.join(1)
        self.sock.close()


def fast_islands(tmp: Path) -> Path:
    shutil.copytree(DATA, tmp, dirs_exist_ok=True)
    man = tmp / "manoeuvres.toml"
    text = man.read_text().replace("clear_hold_s = 5.0", "clear_hold_s = 0.5")
    man.write_text(text.replace("recovery_s = 10.0", "recovery_s = 0.5"))
    return tmp


def cpu_s(pid: int) -> float:
    f = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()  # noqa: SIM115
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def run(n_tracks: int, trials: int, work: Path, ingest: bool, busy_wait: bool = False, slices: int = 10) -> dict:
    islands = load_islands()
    frame = islands.geography.frame
    origin = (frame.origin_lat_deg, frame.origin_lon_deg, frame.origin_alt_amsl_m)
    port = free_udp_port()
    logs = work / f"daemon-{n_tracks}"
    args = ["daemon", "--master", f"udpin:127.0.0.1:{port}", "--config", "multicopter", "--log-dir", str(logs)]
    args += ["--islands", str(fast_islands(work / "islands"))] + (["--busy-wait"] if busy_wait else [])
    with (work / f"daemon-{n_tracks}.log").open("w") as fh:
        proc = start_uamcas(args, fh)
    time.sleep(2.0)
    ap = FakeAutopilot(port, origin)
    background = [ap.track(10_000 + i, 20_000 + (i // 50) * 200, -10_000 + (i % 50) * 400) for i in range(n_tracks)]
    trial_id = 500
    state = {"phase": "settle", "since": time.perf_counter(), "trigger": 0.0, "tick": 0}
    latencies: list[tuple[float, float]] = []  # (on the wire, in the bench), ms
    rss: list[float] = []
    next_tick = time.perf_counter()
    bar = tqdm(total=trials, desc=f"latency, {n_tracks} tracks", unit="trial")
    seen = 0
    deadline = Deadline(30.0 * trials + 60.0, f"{trials} latency trials with {n_tracks} tracks")
    cpu0, wall0 = cpu_s(proc.pid), time.perf_counter()
    try:
        while len(latencies) < trials:
            deadline.check()
            now = time.perf_counter()
            if now < next_tick:
                time.sleep(min(0.002, next_tick - now))
                continue
            next_tick += 0.1  # one 10 Hz tick of autopilot time per 100 ms of wall time
            ap.t_ms += 100
            state["tick"] += 1
            if state["tick"] % 10 == 0:
                ap.heartbeat()
                rss.append(rss_mb(proc.pid))
            ap.position()
            spread(background, 0.08, ap.send, slices)  # the sensor's updates spread over the tick, as a real one's are
            age = time.perf_counter() - state["since"]
            phase = state["phase"]
            new = ap.commands[seen:]
            seen = len(ap.commands)
            for _, _, m in new:
                ap.ack(m.command)
            if phase == "settle":  # the trial track, trusted outside caution (1,670 m), 1,750 m ahead
                ap.send(ap.track(trial_id, 1750.0, 0.0))
                if age > 4.0:
                    state.update(phase="armed")
            elif phase == "armed":
                state["trigger"] = time.perf_counter()
                trigger = ap.track(trial_id, 1650.0, 0.0)  # inside the 1,670 m caution envelope
                state["trigger_ns"] = time.time_ns()  # the kernel stamps receipts on this clock
                ap.send(trigger)
                state.update(phase="wait", since=state["trigger"])
            elif phase == "wait":
                guided = [(t, ns) for t, ns, m in new if m.command == M.MAV_CMD_DO_SET_MODE and int(m.param2) == 4]
                if guided:
                    t, ns = guided[0]
                    if not ns:
                        raise RuntimeError("the kernel gave no receive time stamp (SO_TIMESTAMPNS)")
                    latencies.append(((ns - state["trigger_ns"]) / 1e6, (t - state["trigger"]) * 1e3))
                    bar.update(1)
                    state.update(phase="clear", since=time.perf_counter())
                elif age > 3.0:
                    raise RuntimeError(f"no guided command within 3 s; see {work}/daemon-{n_tracks}.log")
                else:
                    ap.send(ap.track(trial_id, 1650.0, 0.0))
            elif phase == "clear":  # the track is gone; wait for the resume and the quiet sky
                if any(m.command == M.MAV_CMD_DO_SET_MODE and int(m.param2) == 3 for _, _, m in new):
                    state.update(phase="cool", since=time.perf_counter())
                elif age > 15.0:
                    raise RuntimeError(f"no resume (DO_SET_MODE AUTO) within 15 s of the track leaving; "
                                       f"see {work}/daemon-{n_tracks}.log")  # fmt: skip
            elif phase == "cool" and age > 4.5:  # past recovery (0.5 s) and the old track's expiry (3 s)
                trial_id += 1
                state.update(phase="settle", since=time.perf_counter())
        bar.close()
        busy = (cpu_s(proc.pid) - cpu0) / (time.perf_counter() - wall0)
        result: dict = {"tracks": n_tracks, "trials": trials, "slices": slices, "daemon_cpu_pct": round(100 * busy)}
        for k, where in enumerate(("wire", "bench")):
            lat = np.array([pair[k] for pair in latencies])
            result.update({f"{where}_{q}_ms": round(float(np.percentile(lat, p)), 3)
                           for q, p in (("p50", 50), ("p90", 90), ("p99", 99), ("max", 100))})  # fmt: skip
        result["wire_all_ms"] = sorted(round(w, 3) for w, _ in latencies)
        result["rss_max_mb"] = max(rss)
        if ingest:
            result.update(ingest_rate(ap, proc.pid, port))
    finally:
        ap.close()
        stop(proc)
    s = json.loads((logs / "stats.json").read_text())
    result["kernel_drops"] = s["link"].get("kernel_drops")
    result["steps"] = s["daemon"]["steps"]
    result["gc"] = s.get("gc")
    result["handler_errors"] = s["link"].get("handler_errors", 0)
    return result


def spread(frames: list[bytes], over_s: float, send, slices: int = 10) -> None:
    """Send ``frames`` evenly over ``over_s`` seconds, in ``slices`` slices."""
    n = max(1, len(frames) // slices)
    t0 = time.perf_counter()
    for k in range(0, len(frames), n):
        for f in frames[k : k + n]:
            send(f)
        wait = t0 + over_s * (k + n) / len(frames) - time.perf_counter()
        if wait > 0:
            time.sleep(wait)


def ingest_rate(ap: FakeAutopilot, pid: int, port: int) -> dict:
    """ADSB_VEHICLE at a paced 20,000/s and 60,000/s for 4 s each, then as fast as this process can send;
    datagrams the daemon handled (sent minus the kernel's drops) per wall and per CPU second."""
    flood = [ap.track(200_000 + i, 30_000 + (i // 100) * 100, (i % 100) * 100) for i in range(5000)]
    out: dict = {}
    for name, rate in (("paced", 20_000), ("paced_60k", 60_000), ("max", math.inf)):
        out[name] = flood_at(ap, pid, port, lambda sent: flood[sent % 5000 : sent % 5000 + 200], rate)
    return {"ingest": out}


def flood_at(ap: FakeAutopilot, pid: int, port: int, chunk_at, rate: float, seconds: float = 4.0) -> dict:
    """``chunk_at(sent)`` (the next frames) at ``rate`` a second for ``seconds``, the autopilot's state
    between chunks; what the daemon handled (sent minus the kernel's drops) per wall and CPU second."""
    c0, d0, t0, sent = cpu_s(pid), kernel_drops(port), time.perf_counter(), 0
    while time.perf_counter() - t0 < seconds:
        chunk = chunk_at(sent)
        if not chunk:
            break
        for f in chunk:
            ap.send(f)
        sent += len(chunk)
        ap.t_ms += 10
        ap.position()
        ahead = t0 + sent / rate - time.perf_counter()
        if ahead > 0:
            time.sleep(ahead)
    wall = time.perf_counter() - t0
    time.sleep(1.0)  # let it drain
    used, dropped = cpu_s(pid) - c0, kernel_drops(port) - d0
    handled = sent - dropped
    return {"sent_per_s": round(sent / wall), "dropped": dropped, "handled_per_wall_s": round(handled / wall),
            "handled_per_cpu_s": round(handled / used)}  # fmt: skip


def ingest_signed(work: Path) -> dict:
    """60,000 signed ADSB_VEHICLE/s for 4 s into a daemon that requires signing: handled per CPU
    second, kernel drops, and how many the daemon's verifier took (all of them, or the bench says so)."""
    from uamcas_mav.mavlink.signing import timestamp_of

    key = b"\x42" * 32
    (work / "key").write_text(key.hex())
    islands = load_islands()
    frame = islands.geography.frame
    port = free_udp_port()
    logs = work / "daemon-signed"
    args = ["daemon", "--master", f"udpin:127.0.0.1:{port}", "--config", "multicopter", "--log-dir", str(logs),
            "--signing-key", str(work / "key"), "--require-signing"]  # fmt: skip
    with (work / "daemon-signed.log").open("w") as fh:
        proc = start_uamcas(args, fh)
    time.sleep(2.0)
    ap = FakeAutopilot(port, (frame.origin_lat_deg, frame.origin_lon_deg, frame.origin_alt_amsl_m))
    now = timestamp_of(time.time())
    ap.ap.sign(key, 0, now)
    ap.sensor.sign(key, 0, now)
    rate, seconds = 60_000, 4.0
    n = int(rate * seconds)
    flood = [ap.track(300_000 + i % 5000, 30_000 + (i % 5000 // 100) * 100, (i % 100) * 100) for i in range(n)]
    try:
        for _ in range(20):  # acquired: its HEARTBEAT and state, signed
            ap.heartbeat()
            ap.t_ms += 100
            ap.position()
            time.sleep(0.1)
        result = flood_at(ap, proc.pid, port, lambda sent: flood[sent : sent + 200], rate, seconds + 1.0)
    finally:
        ap.close()
        stop(proc)
    s = json.loads((logs / "stats.json").read_text())
    result.update(verifier=s["signing"]["master"], adsb_from_autopilot=s["adsb"].get("from_autopilot"))
    return {"signed_paced_60k": result}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--tracks", type=int, nargs="+", default=[10, 1000], help="background track counts")
    p.add_argument("--no-ingest", action="store_true", help="latency only (ingest runs with the largest count)")
    p.add_argument("--signed", action="store_true", help="the signed ingest only (item 4 above)")
    p.add_argument("--busy-wait", action="store_true", help="the daemon polls its link, not sleeping")
    p.add_argument("--slices", type=int, default=10,
                   help="the background's reports in this many slices a tick (1,000 with 1,000 tracks: one "
                        "datagram at a time, as a receiver sends them)")  # fmt: skip
    a = p.parse_args()
    print(machine())
    work = Path(tempfile.mkdtemp(prefix="uamcas-bench-daemon-"))
    if a.signed:
        print(json.dumps(ingest_signed(work)))
        return
    top = max(a.tracks)
    rows = [
        run(n, a.trials, work, ingest=n == top and not a.no_ingest, busy_wait=a.busy_wait, slices=a.slices)
        for n in a.tracks
    ]
    for r in rows:
        print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in r.items()}))


if __name__ == "__main__":
    main()
