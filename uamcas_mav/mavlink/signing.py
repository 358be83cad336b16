"""MAVLink 2 message signing (mavlink.io, "Message Signing"): the key, and the check of incoming frames.

pymavlink signs outgoing frames well, but its ``check_signature`` records a frame's timestamp for its
stream *before* it compares the signature: one forged frame with a timestamp far ahead, signature
wrong, makes every later genuine frame of that stream look like a replay. Here the signature is
checked first and a stream's timestamp moves only for a frame that verified. Sans-IO: frames in,
verdicts out; the local timestamp comes from the caller.
"""

from __future__ import annotations

import argparse
import hashlib
import hmac
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uamcas_mav.errors import UamcasError

SIGNED_FLAG = mavlink.MAVLINK_IFLAG_SIGNED
SIGNATURE_LEN = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN  # link id (1) + timestamp (6) + signature (6)
#: a new stream is accepted only if its timestamp is at most one minute behind ours (the protocol's rule)
NEW_STREAM_WINDOW = 60 * 100_000  # in the protocol's 10 us units
#: 2015-01-01T00:00:00Z, the protocol's epoch, in Unix seconds
EPOCH_UNIX_S = 1_420_070_400
#: unsigned frames a signing system takes anyway: a telemetry radio's own status (the radio cannot sign;
#: MAVProxy and ArduPilot let the same two through)
UNSIGNED_ALLOWED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS, mavlink.MAVLINK_MSG_ID_RADIO})


class SigningKeyError(UamcasError):
    """A key file that holds no usable key."""


def load_key(path: Path) -> bytes:
    """32 bytes from the file: 64 hex digits as they are, anything else a passphrase hashed with SHA-256
    (what MAVProxy's ``signing setup PASSPHRASE`` does, so one passphrase signs both)."""
    try:
        text = Path(path).read_text().strip()
    except OSError as exc:
        raise SigningKeyError(f"{path}: {exc.strerror}") from None
    if not text:
        raise SigningKeyError(f"{path}: empty; put 64 hex digits or a passphrase in it")
    if re.fullmatch(r"[0-9a-fA-F]{64}", text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode()).digest()


def timestamp_of(unix_s: float) -> int:
    """The protocol's timestamp (10 us units since 2015) of a Unix time."""
    return max(0, int((unix_s - EPOCH_UNIX_S) * 100_000))


def signature(key: bytes, frame_without_signature: bytes) -> bytes:
    """The 6-byte signature of a frame: SHA-256 over the key and everything from the start byte
    through the timestamp, cut to 48 bits."""
    return hashlib.sha256(key + frame_without_signature).digest()[:6]


@dataclass
class Verifier:
    """Which incoming frames to take. ``require``: unsigned frames are dropped (but RADIO_STATUS)."""

    key: bytes
    require: bool = False
    timestamp: int = 0  # ours: the newest of the local clock and the verified frames' timestamps
    streams: dict[tuple[int, int, int], int] = field(default_factory=dict)  # (system, component, link) -> ts
    counts: Counter[str] = field(default_factory=Counter)

    def advance(self, local_timestamp: int) -> None:
        """Move our timestamp to the local clock's (never back)."""
        self.timestamp = max(self.timestamp, local_timestamp)

    def check(self, frame: bytes) -> str:
        """One whole frame's verdict, nothing recorded: ``signed`` or ``unsigned`` (take it), else why not
        (``unsigned_dropped``, ``bad_length``, ``bad_signature``, ``replay``, ``stale_stream``). A link
        that has no peer yet judges strangers' frames by it (``mavlink/peer.py``) without letting them
        move a stream's timestamp."""
        signed = frame[0] == mavlink.PROTOCOL_MARKER_V2 and len(frame) >= 12 and frame[2] & SIGNED_FLAG
        if not signed:
            msgid = frame[5] if frame[0] == mavlink.PROTOCOL_MARKER_V1 else _msgid(frame)
            return "unsigned_dropped" if self.require and msgid not in UNSIGNED_ALLOWED else "unsigned"
        if len(frame) != 12 + frame[1] + SIGNATURE_LEN:
            return "bad_length"
        if not hmac.compare_digest(signature(self.key, frame[:-6]), frame[-6:]):
            return "bad_signature"
        ts = int.from_bytes(frame[-12:-6], "little")
        last = self.streams.get((frame[5], frame[6], frame[-13]))
        if last is not None and ts <= last:
            return "replay"
        if last is None and ts + NEW_STREAM_WINDOW < self.timestamp:
            return "stale_stream"
        return "signed"

    def accept(self, frame: bytes) -> bool:
        """One whole frame (MAVLink 1 or 2): take it or not, counted either way by reason."""
        verdict = self.check(frame)
        self.counts[verdict] += 1
        if verdict != "signed":
            return verdict == "unsigned"
        ts = int.from_bytes(frame[-12:-6], "little")
        self.streams[(frame[5], frame[6], frame[-13])] = ts  # only now: the frame is genuine
        self.timestamp = max(self.timestamp, ts)
        return True


def _msgid(frame: bytes) -> int:
    return frame[7] | frame[8] << 8 | frame[9] << 16 if len(frame) >= 10 else -1


def frames(datagram: bytes) -> tuple[list[bytes], int]:
    """The whole frames at the start of a datagram, back to back (a UDP datagram carries whole frames),
    and how many bytes after them are not one."""
    out: list[bytes] = []
    at, n = 0, len(datagram)
    while at < n:
        magic = datagram[at]
        if magic == mavlink.PROTOCOL_MARKER_V2 and at + 3 <= n:
            size = 12 + datagram[at + 1] + (SIGNATURE_LEN if datagram[at + 2] & SIGNED_FLAG else 0)
        elif magic == mavlink.PROTOCOL_MARKER_V1 and at + 2 <= n:
            size = 8 + datagram[at + 1]
        else:
            break
        if at + size > n:
            break
        out.append(datagram[at : at + size])
        at += size
    return out, n - at


@dataclass(frozen=True)
class Signing:
    """A program's signing options: the key, and whether unsigned frames are dropped."""

    key: bytes
    require: bool = False


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--signing-key", type=Path, default=None, metavar="FILE",
                   help="sign MAVLink 2 frames sent and check those received: the file holds 64 hex digits or a "
                        "passphrase (hashed as MAVProxy's 'signing setup' does)")  # fmt: skip
    p.add_argument("--require-signing", action="store_true",
                   help="with --signing-key: drop (and count) unsigned frames, but a radio's RADIO_STATUS")  # fmt: skip


def from_arguments(args: argparse.Namespace) -> Signing | None:
    if args.require_signing and args.signing_key is None:
        raise SigningKeyError("--require-signing needs --signing-key FILE")
    return None if args.signing_key is None else Signing(load_key(args.signing_key), args.require_signing)
