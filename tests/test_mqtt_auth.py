"""An authenticated broker: the shipped docker/mosquitto-secure.conf and docker/mosquitto.acl on a real
mosquitto started here (free port, loopback), with a CA, a certificate and a password file made by
scripts/mqtt-credentials. TLS and a password get the daemon's events through; the ACL keeps a vehicle
under its own prefix; a wrong password or an untrusted certificate is one clear error line, and the
outbox keeps every event until it can deliver."""

from __future__ import annotations

import asyncio
import contextlib
import getpass
import json
import logging
import socket
import ssl
import subprocess
from pathlib import Path

import aiomqtt
import pytest

from tests.daemon_harness import daemon_args, free_udp_port, log_has, process, wait_for
from tests.mqtt_broker import MOSQUITTO, free_tcp_port
from uamcas_mav.mqtt.publisher import MqttPublisher

ROOT = Path(__file__).resolve().parents[1]
USERS = {"sys1": "vehicle-one-secret", "ops": "operations-secret"}


@pytest.fixture
def secure_broker(tmp_path):
    """mosquitto with the shipped secure config, only its port and file locations changed."""
    creds = tmp_path / "creds"
    subprocess.run([str(ROOT / "scripts/mqtt-credentials"), str(creds), "localhost",
                    *(f"{u}:{p}" for u, p in USERS.items())], check=True, capture_output=True, timeout=60)  # fmt: skip
    port = free_tcp_port()
    conf = (ROOT / "docker/mosquitto-secure.conf").read_text()
    here = {"listener 8883": f"listener {port} 127.0.0.1", "/mosquitto/config/acl": str(ROOT / "docker/mosquitto.acl"),
            "/mosquitto/config/passwd": str(creds / "passwd"), "/mosquitto/certs/": f"{creds}/",
            "/mosquitto/data/": f"{tmp_path}/"}  # fmt: skip
    for inside, there in here.items():
        assert inside in conf, inside
        conf = conf.replace(inside, there)
    (tmp_path / "mosquitto.conf").write_text(conf + f"user {getpass.getuser()}\nlog_type all\n")
    log = (tmp_path / "mosquitto.log").open("w")
    proc = subprocess.Popen([MOSQUITTO, "-c", str(tmp_path / "mosquitto.conf")], stdout=log, stderr=subprocess.STDOUT)
    try:
        wait_for(lambda: _listening(port), 10, "mosquitto up")
        yield port, creds
    finally:
        proc.terminate()
        proc.wait(10)
        log.close()


def _listening(port: int) -> bool:
    try:
        socket.create_connection(("127.0.0.1", port), 0.2).close()
    except OSError:
        return False
    return True


def client(port: int, creds: Path, user: str, password: str | None = None, **kw) -> aiomqtt.Client:
    ctx = ssl.create_default_context(cafile=str(creds / "ca.crt"))
    return aiomqtt.Client("localhost", port, username=user, password=password or USERS[user], tls_context=ctx, **kw)


async def collect(port: int, creds: Path, topic: str, seconds: float, ready: asyncio.Event,
                  until=lambda got: False) -> list[tuple[str, dict]]:  # fmt: skip
    """What ``ops`` receives on ``topic`` for ``seconds``, or until ``until(got)``."""
    got: list[tuple[str, dict]] = []
    async with client(port, creds, "ops") as c:
        await c.subscribe(topic, qos=1)
        ready.set()
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(seconds):
                async for m in c.messages:
                    got.append((str(m.topic), json.loads(bytes(m.payload))))  # type: ignore[arg-type]
                    if until(got):
                        break
    return got


def test_tls_and_a_password_get_the_daemons_events_through(secure_broker, tmp_path) -> None:
    """The daemon as an operator starts it: mqtts://, the CA, the password from a file. The operations
    centre (user ops) sees its status and gets an answer to a replay request, both through the ACL."""
    port, creds = secure_broker
    (pw := tmp_path / "sys1.password").write_text(USERS["sys1"] + "\n")
    log = tmp_path / "daemon.log"
    args = daemon_args(free_udp_port(), "multicopter", tmp_path / "d", "--mqtt", f"mqtts://sys1@localhost:{port}",
                       "--mqtt-ca", str(creds / "ca.crt"), "--mqtt-password-file", str(pw))  # fmt: skip

    async def ops() -> list[tuple[str, dict]]:
        ready = asyncio.Event()
        answered = lambda got: any(t.endswith("/replay/done") for t, _ in got)  # noqa: E731
        task = asyncio.create_task(collect(port, creds, "uamcas/v1/#", 15.0, ready, answered))
        await ready.wait()
        await asyncio.to_thread(wait_for, lambda: log_has(log, "MQTT connected"), 20, "the daemon on the broker")
        async with client(port, creds, "ops", identifier="ops-asks") as c:
            await c.publish("uamcas/v1/sys1/replay/request", b'{"from_seq": 1}', qos=1)
        return await task

    with process(args, log):
        got = asyncio.run(ops())
    assert f"MQTT connected to localhost:{port} (TLS)" in log.read_text()
    assert ("uamcas/v1/sys1/status", {"state": "online"}) in [(t, e.get("data")) for t, e in got]
    done = [e for t, e in got if t == "uamcas/v1/sys1/replay/done"]
    assert done and done[0]["from_seq"] == 1  # the request went through the ACL and the answer came back


def test_the_acl_keeps_a_vehicle_under_its_own_prefix(secure_broker) -> None:
    port, creds = secure_broker

    async def run() -> list[str]:
        ready = asyncio.Event()
        ended = lambda got: any(t == "uamcas/v1/sys1/done" for t, _ in got)  # noqa: E731
        task = asyncio.create_task(collect(port, creds, "uamcas/v1/#", 5.0, ready, ended))
        await ready.wait()
        async with client(port, creds, "sys1", identifier="sys1-test") as c:
            await c.publish("uamcas/v1/sys2/alert", b'{"seq": 1, "vehicle": "sys2"}', qos=1)  # not its prefix
            await c.publish("uamcas/v1/sys1/alert", b'{"seq": 1, "vehicle": "sys1"}', qos=1)
            await c.publish("uamcas/v1/sys1/done", b"{}", qos=1)  # after both, in order: the end
        return [t for t, _ in await task]

    topics = asyncio.run(run())
    assert "uamcas/v1/sys1/alert" in topics and "uamcas/v1/sys2/alert" not in topics, topics


@pytest.mark.parametrize("fault", ["wrong password", "untrusted certificate"])
def test_a_refused_connection_is_one_clear_line_and_the_outbox_keeps_every_event(fault, secure_broker, tmp_path,
                                                                                  caplog) -> None:  # fmt: skip
    port, creds = secure_broker
    other = tmp_path / "other-ca"
    subprocess.run([str(ROOT / "scripts/mqtt-credentials"), str(other), "localhost", "x:y"], check=True,
                   capture_output=True, timeout=60)  # fmt: skip
    ca = creds / "ca.crt" if fault == "wrong password" else other / "ca.crt"
    password = "not-the-password" if fault == "wrong password" else USERS["sys1"]
    pub = MqttPublisher(f"mqtts://sys1@localhost:{port}", "sys1", tmp_path / "outbox.jsonl", ca_file=ca,
                        password=password)  # fmt: skip

    async def run() -> list[str]:
        task = asyncio.create_task(pub.run())
        for k in range(5):
            pub.event("alert", float(k), {"level": "CAUTION", "reason": f"event {k}", "track": None})
            await asyncio.sleep(0.8)  # several reconnect attempts
        assert not pub.connected and len(pub.outbox.pending) == 5 and pub.stats["connect_failures"] >= 3
        # fixed: the right password / the broker's own CA; everything kept goes out, in order
        pub._password, pub._tls = USERS["sys1"], ssl.create_default_context(cafile=str(creds / "ca.crt"))
        ready = asyncio.Event()
        seen = asyncio.create_task(collect(port, creds, "uamcas/v1/sys1/alert", 10.0, ready,
                                           lambda got: len(got) >= 5))
        await ready.wait()
        await asyncio.to_thread(wait_for, lambda: not pub.outbox.pending, 10, "the outbox delivered")
        got = await seen
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        return [e["data"]["reason"] for _, e in got]

    with caplog.at_level(logging.ERROR, logger="uamcas.mqtt"):
        reasons = asyncio.run(run())
    pub.close()
    lines = [r.getMessage() for r in caplog.records if r.name == "uamcas.mqtt" and r.levelno == logging.ERROR]
    want = "refused the credentials of sys1" if fault == "wrong password" else "TLS failed, the broker's certificate"
    assert len(lines) == 1 and want in lines[0], lines  # one line, however many attempts
    assert reasons == [f"event {k}" for k in range(5)]
