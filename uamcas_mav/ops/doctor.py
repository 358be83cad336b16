"""``uamcas doctor``: what an operator checks before trusting the daemon on a link — the versions,
the flight stack on ``--master``, which of the daemon's streams arrive at what rate (and whether
they start when asked, as the daemon will ask), link health (frames lost by sequence number, frames
that failed their CRC), the autopilot's clock against this machine's, and whether the broker takes
a connection. Run it where the daemon would run, before starting the daemon: it binds the same
port. Exit 0 when nothing stops the daemon from working, 1 otherwise, each problem on one line.
"""

from __future__ import annotations

import argparse
import asyncio
import importlib.metadata
import json
import platform
import shutil
import socket
import subprocess
import time
from collections import Counter
from typing import Any

import aiomqtt
from pymavlink import mavutil

from uamcas_mav import __version__
from uamcas_mav.daemon.stacks import handler_for
from uamcas_mav.daemon.streams import OWN_STATE, WANTED
from uamcas_mav.errors import UamcasError
from uamcas_mav.islands import load_islands
from uamcas_mav.mavlink.endpoint import Endpoint, parse_endpoint
from uamcas_mav.mavlink.peer import PeerGate, autopilot_rule
from uamcas_mav.mqtt.publisher import parse_mqtt_url, tls_context
from uamcas_mav.peers import gcs

M = mavutil.mavlink
PACKAGES = ("pymavlink", "mavsdk", "aiomqtt", "numpy", "pyproj", "fastcrc")
MAX_LOSS = 0.05  # more frames lost than this on loopback or a companion's serial line is a fault
MAX_CLOCK_OFFSET_S = 5.0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("doctor", help="check versions, the autopilot link, its streams and clock, the broker")
    p.add_argument("--master", help="the autopilot link the daemon would use (URL as for uamcas daemon)")
    p.add_argument("--listen", type=float, default=5.0, help="wall seconds to measure the streams")
    p.add_argument("--no-request", action="store_true", help="only listen: do not ask for missing streams")
    p.add_argument("--mqtt", help="broker URL to try (mqtt://host:port)")
    p.add_argument("--json", action="store_true", help="the report as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    report: dict[str, Any] = {"versions": versions()}
    problems: list[str] = []
    if args.master:
        report["link"] = probe_link(args.master, args.listen, not args.no_request, problems)
    if args.mqtt:
        report["broker"] = probe_broker(args.mqtt, problems)
    report["problems"] = problems
    print(json.dumps(report, indent=1) if args.json else render(report))
    return 1 if problems else 0


def versions() -> dict[str, str]:
    out = {"uamcas": __version__, "python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "not installed"
    mosquitto = shutil.which("mosquitto") or ("/usr/sbin/mosquitto" if shutil.which("/usr/sbin/mosquitto") else None)
    if mosquitto:
        r = subprocess.run([mosquitto, "-h"], capture_output=True, text=True, timeout=5)
        out["mosquitto"] = (r.stdout or r.stderr).splitlines()[0].removeprefix("mosquitto version ").strip()
    return out


def probe_link(url: str, listen_s: float, request: bool, problems: list[str]) -> dict[str, Any]:
    ep = parse_endpoint(url)
    before = None
    if ep.kind == "udpin":  # who would earn the daemon's peer, and who spoke before it (mavlink/peer.py)
        peer, gate = earn_peer(ep, max(3.0, listen_s))
        if peer is None:
            problems.append(f"no autopilot: {url}: no autopilot HEARTBEAT within {max(3.0, listen_s):.0f} s "
                            f"({gate.summary()})")  # fmt: skip
            return {"url": url, "autopilot": None, "before_autopilot": dict(gate.counts)}
        before = gate.before(peer)
        if before is not None:
            problems.append(f"SECURITY: {before}: the daemon refuses them, but they are on its port")
    try:
        conn = gcs.connect(url, timeout_s=max(3.0, listen_s))
    except UamcasError as exc:
        problems.append(f"no autopilot: {exc}")
        return {"url": url, "autopilot": None}
    try:
        hb = conn.messages["HEARTBEAT"]
        handler = handler_for(hb, conn.mav, load_islands().geography.frame, 2.0)
        out: dict[str, Any] = {"url": url, "autopilot": handler.name, "system": conn.target_system,
                               "component": conn.target_component, "mav_type": hb.type,
                               "mode": handler.mode_name(int(hb.custom_mode)),
                               "armed": bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)}  # fmt: skip
        if before is not None:
            out["before_autopilot"] = before
        first = measure(conn, listen_s)
        out["streams"] = first["rates"]
        missing = [w for w in WANTED if w.periodic and first["rates"].get(w.name, 0.0) < 0.5 * w.rate_hz]
        if missing and request:  # (a stock port sends HEARTBEAT only: its clock is measured from the second window)
            for w in missing:  # as the daemon asks (docs/daemon.md, "Streams")
                conn.mav.command_long_send(conn.target_system, conn.target_component,
                                           M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, w.msg_id, 1e6 / w.rate_hz,
                                           0, 0, 0, 0, 0)  # fmt: skip
            again = measure(conn, listen_s)
            out["streams_after_request"] = again["rates"]
            if "speed" not in first["clock"] and "speed" in again["clock"]:
                speed = again["clock"]["speed"]
                out["streams"] = {k: round(v / speed, 1) for k, v in first["wall_rates"].items()}
            first = _merge(first, again)
            rates = again["rates"]
        else:
            rates = first["rates"]
        for w in WANTED:
            if w.periodic and rates.get(w.name, 0.0) < 0.5 * w.rate_hz:
                sev = "the daemon cannot fly without it" if w.msg_id == OWN_STATE else "the daemon will ask for it"
                problems.append(f"{w.name} at {rates.get(w.name, 0.0):.1f} Hz, wanted {w.rate_hz:g} Hz ({sev})")
        out["link"] = first["link"]
        if first["link"]["loss"] > MAX_LOSS:
            problems.append(f"{100 * first['link']['loss']:.1f} % of frames lost (sequence gaps)")
        out["clock"] = first["clock"]
        clock = first["clock"]
        if clock.get("boot_went_back"):
            problems.append("the autopilot's time_boot_ms went backwards: it rebooted during the check")
        offset = clock.get("unix_offset_s")
        if offset is not None and abs(offset) > MAX_CLOCK_OFFSET_S:
            problems.append(f"the autopilot's UTC (SYSTEM_TIME) is {offset:+.1f} s off this machine's")
        return out
    finally:
        conn.close()


def earn_peer(ep: Endpoint, timeout_s: float) -> tuple[tuple[str, int] | None, PeerGate]:
    """Listen on the daemon's port as the daemon does until an address earns its peer (an autopilot
    HEARTBEAT; unsigned: the doctor has no key): that address, or None; and what the others sent."""
    gate = PeerGate(autopilot_rule())
    host = "127.0.0.1" if ep.host == "localhost" else ep.host
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind((host, ep.port))
        end = time.monotonic() + timeout_s
        while (left := end - time.monotonic()) > 0:
            sock.settimeout(left)
            try:
                data, addr = sock.recvfrom(65536)
            except TimeoutError:
                break
            if gate.judge(data, addr, time.monotonic()) is None:
                return addr, gate
    return None, gate


def measure(conn: Any, listen_s: float) -> dict[str, Any]:
    """Messages of the autopilot's system for ``listen_s``: rates, sequence gaps, CRC failures, clocks."""
    counts: Counter[str] = Counter()
    last_seq: dict[tuple[int, int], int] = {}
    lost = 0
    errors0 = conn.mav.total_receive_errors
    boots: list[tuple[float, float]] = []  # (wall, time_boot_ms / 1000)
    unix_offsets: list[float] = []
    went_back = False
    start = time.monotonic()
    while (now := time.monotonic()) < start + listen_s:
        m = conn.recv_match(blocking=True, timeout=0.2)
        if m is None or m.get_type() == "BAD_DATA" or m.get_srcSystem() != conn.target_system:
            continue
        key = (m.get_srcSystem(), m.get_srcComponent())
        seq = m.get_seq()
        if key in last_seq:
            lost += (seq - last_seq[key] - 1) % 256
        last_seq[key] = seq
        counts[m.get_type()] += 1
        if key[1] == conn.target_component:
            boot = getattr(m, "time_boot_ms", None)
            if boot is not None:
                went_back |= bool(boots) and boot / 1000.0 < boots[-1][1] - 1.0
                boots.append((now, boot / 1000.0))
            if m.get_type() == "SYSTEM_TIME" and m.time_unix_usec:
                unix_offsets.append(m.time_unix_usec / 1e6 - time.time())
    elapsed = time.monotonic() - start
    frames = sum(counts.values())
    clock: dict[str, Any] = {"boot_went_back": went_back}
    if len(boots) >= 2 and boots[-1][0] > boots[0][0]:
        clock["speed"] = round((boots[-1][1] - boots[0][1]) / (boots[-1][0] - boots[0][0]), 2)  # sim s per wall s
    if unix_offsets:
        clock["unix_offset_s"] = round(sorted(unix_offsets)[len(unix_offsets) // 2], 3)
    link = {"frames": frames, "lost": lost, "loss": lost / max(1, frames + lost),
            "crc_errors": conn.mav.total_receive_errors - errors0}  # fmt: skip
    per_s = elapsed * clock.get("speed", 1.0)  # rates per second of the autopilot's clock: what the daemon asks for
    return {"rates": {k: round(v / per_s, 1) for k, v in sorted(counts.items())},
            "wall_rates": {k: round(v / elapsed, 1) for k, v in sorted(counts.items())}, "link": link, "clock": clock}


def _merge(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    link = {k: a["link"][k] + b["link"][k] for k in ("frames", "lost", "crc_errors")}
    link["loss"] = link["lost"] / max(1, link["frames"] + link["lost"])
    return {"rates": b["rates"], "link": link, "clock": {**a["clock"], **b["clock"]}}


def probe_broker(url: str, problems: list[str]) -> dict[str, Any]:
    b = parse_mqtt_url(url)
    host, port = b.host, b.port

    async def connect() -> None:
        async with aiomqtt.Client(host, port, timeout=5.0, identifier="uamcas-doctor", username=b.username,
                                  password=b.password, tls_context=tls_context(None) if b.tls else None):  # fmt: skip
            pass

    try:
        asyncio.run(asyncio.wait_for(connect(), 8.0))
    except (aiomqtt.MqttError, OSError, TimeoutError) as exc:
        problems.append(f"broker {url}: {exc or type(exc).__name__}")
        return {"url": url, "reachable": False}
    return {"url": url, "reachable": True}


def render(r: dict[str, Any]) -> str:
    lines = ["versions: " + ", ".join(f"{k} {v}" for k, v in r["versions"].items())]
    link = r.get("link")
    if link is not None:
        if link.get("autopilot") is None:
            lines.append(f"link {link['url']}: no autopilot")
        else:
            lines.append(f"link {link['url']}: {link['autopilot']} (system {link['system']}, component "
                         f"{link['component']}, MAV_TYPE {link['mav_type']}), {link['mode']}, "
                         f"{'armed' if link['armed'] else 'disarmed'}")  # fmt: skip
            lines.append("  streams (per second of the autopilot's clock): " + _rates(link["streams"]))
            if "streams_after_request" in link:
                lines.append("  after asking as the daemon does: " + _rates(link["streams_after_request"]))
            h = link["link"]
            lines.append(f"  link health: {h['frames']} frames, {h['lost']} lost ({100 * h['loss']:.1f} %), "
                         f"{h['crc_errors']} bad CRC")  # fmt: skip
            c = link["clock"]
            speed = f"{c['speed']:g}x this machine's" if "speed" in c else "not measured (no time_boot_ms)"
            unix = f", UTC offset {c['unix_offset_s']:+.3f} s" if "unix_offset_s" in c else ", no SYSTEM_TIME"
            lines.append(f"  autopilot clock: runs {speed}{unix}")
    if "broker" in r:
        b = r["broker"]
        lines.append(f"broker {b['url']}: {'reachable' if b['reachable'] else 'NOT reachable'}")
    lines += [f"PROBLEM: {p}" for p in r["problems"]] or ["no problems found"]
    return "\n".join(lines)


def _rates(rates: dict[str, float]) -> str:
    wanted = {w.name for w in WANTED}
    shown = {k: v for k, v in rates.items() if k in wanted or k == "HEARTBEAT"}
    return ", ".join(f"{k} {v:g} Hz" for k, v in shown.items()) or "none"
