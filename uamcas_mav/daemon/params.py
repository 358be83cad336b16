"""Reading named parameters from the autopilot (the MAVLink parameter protocol), sans-IO.

PARAM_REQUEST_READ by name, one request per name, all at once; a PARAM_VALUE is matched by its
``param_id`` (ArduPilot answers an unknown name with some *other* parameter, so an answer is never
taken by order). Unanswered names are asked again after ``RETRY_S``, ``MAX_ATTEMPTS`` times in all;
then they are reported absent. A stack that does not have a parameter is a fact, not an error.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

RETRY_S = 1.0
MAX_ATTEMPTS = 3


def _name(raw: Any) -> str:
    text = raw.decode(errors="replace") if isinstance(raw, bytes | bytearray) else str(raw)
    return text.rstrip("\x00")


class ParamReader:
    def __init__(self, mav: Any, target: tuple[int, int] = (1, 1)) -> None:
        self.mav = mav
        self.target = target
        self.values: dict[str, float] = {}
        self.absent: set[str] = set()
        self._open: dict[str, tuple[float, int]] = {}  # name -> (asked at, attempts)
        self.stats: Counter[str] = Counter()

    @property
    def done(self) -> bool:
        return not self._open

    def read(self, names: list[str], now_s: float) -> list[Any]:
        fresh = [n for n in names if n not in self.values and n not in self._open]
        for n in fresh:
            self._open[n] = (now_s, 1)
            self.absent.discard(n)
        self.stats["requests"] += len(fresh)
        return [self._request(n) for n in fresh]

    def _request(self, name: str) -> Any:
        return self.mav.param_request_read_encode(*self.target, name.encode(), -1)

    def on_value(self, msg: Any) -> bool:
        """A PARAM_VALUE; True when it answered one of the open requests."""
        name = _name(msg.param_id)
        if name not in self._open:
            return False
        del self._open[name]
        self.values[name] = float(msg.param_value)
        return True

    def poll(self, now_s: float) -> list[Any]:
        out = []
        for name, (asked, attempts) in list(self._open.items()):
            if now_s - asked < RETRY_S:
                continue
            if attempts >= MAX_ATTEMPTS:
                del self._open[name]
                self.absent.add(name)
                self.stats["absent"] += 1
                continue
            self._open[name] = (now_s, attempts + 1)
            self.stats["retries"] += 1
            out.append(self._request(name))
        return out
