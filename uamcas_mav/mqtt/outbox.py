"""The persisted outbox: QoS-1 events wait here, on disk, until the broker has acknowledged them.

aiomqtt raises at once when publishing while the broker is down, and paho's in-memory resend
queue is gone after a daemon restart; mosquitto's own persistence is off by default. So the
no-loss guarantee is the daemon's: every event is appended to a journal (one JSON line, flushed)
before it is published, its PUBACK appends an ack line, and on start the journal is replayed.
Bounded: past ``max_pending`` the oldest undelivered events are dropped and counted (a
subscriber sees the gap in ``seq``). The journal is compacted whenever nothing is pending; it keeps
the newest ``HISTORY`` delivered events, marked delivered, for a subscriber's replay request.
"""

from __future__ import annotations

import json
import logging
import os
from collections import Counter, deque
from pathlib import Path
from typing import NamedTuple

_log = logging.getLogger(__name__)
MAX_PENDING = 100_000
HISTORY = 10_000  # delivered events kept for a subscriber's replay request (mqtt/publisher.py)


class Entry(NamedTuple):
    seq: int
    topic: str
    payload: bytes
    retain: bool


class Outbox:
    def __init__(self, path: Path | None, max_pending: int = MAX_PENDING, history: int = HISTORY) -> None:
        self.path = path
        self.max_pending = max_pending
        self.pending: deque[Entry] = deque()
        self.history: deque[Entry] = deque(maxlen=history)  # the newest delivered, oldest first
        self.next_seq = 1
        self.stats: Counter[str] = Counter()
        self._fh = None
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._replay(path)
            self._fh = path.open("a")

    def _replay(self, path: Path) -> None:
        if not path.exists():
            return
        entries: dict[int, Entry] = {}
        done: dict[int, Entry] = {}
        for n, line in enumerate(path.read_text().splitlines(), 1):
            try:
                rec = json.loads(line)
                if "ack" in rec:
                    acked = entries.pop(int(rec["ack"]), None)
                    if acked is not None:
                        done[acked.seq] = acked
                    self.next_seq = max(self.next_seq, int(rec["ack"]) + 1)
                else:
                    e = Entry(int(rec["seq"]), rec["topic"], rec["payload"].encode(), bool(rec.get("retain")))
                    (done if rec.get("delivered") else entries)[e.seq] = e
                    self.next_seq = max(self.next_seq, e.seq + 1)
            except (ValueError, KeyError, TypeError):
                self.stats["journal_bad_line"] += 1  # a torn last line after a crash
                _log.warning("%s:%d: unreadable journal line dropped", path, n)
        self.pending.extend(entries[k] for k in sorted(entries))
        self.history.extend(done[k] for k in sorted(done))
        self.stats["replayed"] = len(self.pending)
        self._compact()

    def _compact(self) -> None:
        assert self.path is not None
        tmp = self.path.with_suffix(".tmp")
        with tmp.open("w") as fh:  # a line at a time: the whole history as one string would be a peak of memory
            for e in self.history:
                fh.write(json.dumps({"seq": e.seq, "topic": e.topic, "payload": e.payload.decode(), "retain": e.retain,
                                     "delivered": True}) + "\n")  # fmt: skip
            for e in self.pending:
                fh.write(json.dumps({"seq": e.seq, "topic": e.topic, "payload": e.payload.decode(),
                                     "retain": e.retain}) + "\n")  # fmt: skip
            if not self.pending:
                fh.write(json.dumps({"ack": self.next_seq - 1}) + "\n")  # keeps the sequence across restarts
        os.replace(tmp, self.path)

    def _write(self, record: dict) -> None:
        if self._fh is not None:
            self._fh.write(json.dumps(record) + "\n")
            self._fh.flush()

    def add(self, topic: str, make_payload, retain: bool = False) -> Entry:
        """``make_payload(seq) -> bytes``: the payload carries its own sequence number."""
        seq = self.next_seq
        self.next_seq += 1
        e = Entry(seq, topic, make_payload(seq), retain)
        if len(self.pending) >= self.max_pending:
            lost = self.pending.popleft()
            self.stats["overflow_dropped"] += 1
            self._write({"ack": lost.seq})
        self.pending.append(e)
        self._write({"seq": seq, "topic": topic, "payload": e.payload.decode(), "retain": retain})
        self.stats["added"] += 1
        return e

    def peek(self) -> Entry | None:
        return self.pending[0] if self.pending else None

    def delivered(self, seq: int) -> None:
        if self.pending and self.pending[0].seq == seq:
            self.history.append(self.pending.popleft())
            self.stats["delivered"] += 1
            self._write({"ack": seq})
            if not self.pending and self.path is not None and self.stats["delivered"] % 1000 == 0:
                self._compact_open()

    def replay(self, from_seq: int, to_seq: int) -> tuple[list[Entry], list[int]]:
        """The delivered events from ``from_seq`` to ``to_seq`` still kept, and the seqs no longer kept.
        (Pending ones are not listed: they go out anyway, in order.)"""
        kept = {e.seq: e for e in self.history if from_seq <= e.seq <= to_seq}
        pending = {e.seq for e in self.pending}
        gone = [q for q in range(from_seq, to_seq + 1) if q not in kept and q not in pending and q < self.next_seq]
        return [kept[q] for q in sorted(kept)], gone

    def _compact_open(self) -> None:
        if self._fh is not None:
            self._fh.close()
        self._compact()
        assert self.path is not None
        self._fh = self.path.open("a")

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
