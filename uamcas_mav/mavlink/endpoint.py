"""One parser for the endpoint spellings users know (pymavlink and MAVSDK).

pymavlink: ``udpin:0.0.0.0:14540``, ``udpout:127.0.0.1:14550``, ``udp:...`` (= udpin),
``tcp:127.0.0.1:5760``, ``/dev/ttyUSB0`` or ``/dev/ttyUSB0,57600``.
MAVSDK: ``udpin://0.0.0.0:14540``, ``udpout://127.0.0.1:14550``, ``udp://:14540`` (= listen),
``tcp://127.0.0.1:5760``, ``tcpout://...``, ``serial:///dev/ttyUSB0:57600``.
"""

from __future__ import annotations

import ipaddress
import socket
from dataclasses import dataclass
from typing import Literal

from uamcas_mav.errors import UamcasError

Kind = Literal["udpin", "udpout", "tcp", "serial"]


class EndpointError(UamcasError, ValueError):
    """A connection string that is neither a pymavlink nor a MAVSDK spelling."""


@dataclass(frozen=True)
class Endpoint:
    kind: Kind
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 57600

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"serial:{self.device}:{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"


def parse_endpoint(url: str) -> Endpoint:
    text = url.strip()
    if not text:
        raise EndpointError("empty connection string")
    if text.startswith("/dev/") or text.startswith("COM"):
        device, _, baud = text.partition(",")
        return Endpoint("serial", device=device, baud=_int(baud or "57600", url, "baud rate"))
    scheme, sep, rest = text.partition("://")
    if not sep:
        scheme, sep, rest = text.partition(":")
        if not sep:
            raise EndpointError(f"{url!r}: expected SCHEME:HOST:PORT or SCHEME://HOST:PORT")
    scheme = scheme.lower()
    if scheme == "serial":
        device, _, baud = rest.rpartition(":") if rest.count(":") else (rest, "", "57600")
        if not device:
            raise EndpointError(f"{url!r}: no serial device")
        return Endpoint("serial", device=device, baud=_int(baud or "57600", url, "baud rate"))
    kinds = {"udpin": "udpin", "udp": "udpin", "udpout": "udpout", "tcp": "tcp", "tcpout": "tcp", "tcpin": "tcp"}
    if scheme not in kinds:
        raise EndpointError(f"{url!r}: unknown scheme {scheme!r} (udpin, udpout, udp, tcp, serial)")
    host, colon, port = rest.rpartition(":")
    if not colon:
        raise EndpointError(f"{url!r}: no port")
    kind: Kind = kinds[scheme]  # type: ignore[assignment]
    if not host:
        if kind == "udpout":
            raise EndpointError(f"{url!r}: udpout needs a host to send to")
        host = "0.0.0.0"
    host = _address(host.strip("[]"), url)
    p = _int(port, url, "port")
    if not 0 < p < 65536:
        raise EndpointError(f"{url!r}: port {p} out of range")
    return Endpoint(kind, host=host, port=p)


def _address(host: str, url: str) -> str:
    """An IP address as given; a host name (a compose service's, ``localhost``) resolved once, here, so
    that a name that does not resolve is an error at start-up rather than a silent send to nowhere."""
    try:
        ipaddress.ip_address(host)
        return host
    except ValueError:
        pass
    try:
        return str(socket.getaddrinfo(host, None, socket.AF_INET, socket.SOCK_DGRAM)[0][4][0])
    except (OSError, UnicodeError) as exc:
        raise EndpointError(f"{url!r}: {host!r} is neither an IP address nor a host name that resolves") from exc


def _int(text: str, url: str, what: str) -> int:
    try:
        return int(text)
    except ValueError as exc:
        raise EndpointError(f"{url!r}: {what} {text!r} is not a number") from exc
