"""The simulation's state at one instant, put back in place later: what lets the lockstep SITL step
ahead speculatively (``sim_vehicles.sitl``) and undo that step when the companion's answer changes it.

What is copied: every object of a class defined in ``sim_vehicles`` (the simulation's own state:
autopilot, vehicle, mission, intruders, sensor, their stats), the containers and arrays they hold, and
the state of the random generators they draw from. What is kept by reference: everything else — the
islands and scenario (frozen configuration), pymavlink and pyproj objects, numbers, strings. Objects
are restored in place (``__dict__`` put back), so every reference to them stays valid; sharing inside
the graph (one generator drawn by the intruders and the sensor) is kept by a memo.

``tests/test_lockstep_speculation.py`` flies whole flights with every speculative step undone and taken
again: a piece of state this misses makes that flight differ from the plain one.
"""

from __future__ import annotations

from collections import Counter, deque
from enum import Enum
from typing import Any

import numpy as np

#: kept by reference: values that cannot change in place; other types join as they are met
_KEPT: set[type] = {int, float, bool, str, bytes, type(None), complex, range}
_OWN_PREFIX = "sim_vehicles"


#: classes whose objects are restored in place (the simulation's own, not frozen), found as they are met
_OWN: set[type] = set()


def _own_state(t: type, v: Any) -> bool:
    """An object of the simulation's own that can change: restored in place (frozen records and enum
    members never change)."""
    if not t.__module__.startswith(_OWN_PREFIX) or not hasattr(v, "__dict__") or isinstance(v, Enum):
        return False
    params = getattr(t, "__dataclass_params__", None)
    return params is None or not params.frozen


class Snapshot:
    def __init__(self, *roots: Any) -> None:
        self._memo: dict[int, Any] = {}
        self._objects: list[tuple[Any, dict[str, Any]]] = []
        self._generators: list[tuple[np.random.Generator, dict[str, Any]]] = []
        for root in roots:
            self._copy(root)

    def restore(self) -> None:
        """Every object back to its state when taken (once: the copies become the live state)."""
        for obj, saved in self._objects:
            d = obj.__dict__
            d.clear()
            d.update(saved)
        for g, state in self._generators:
            g.bit_generator.state = state

    def _copy(self, v: Any) -> Any:
        t = type(v)
        kept = _KEPT
        if t in kept:
            return v
        key = id(v)
        memo = self._memo
        if key in memo:
            return memo[key]
        copy = self._copy
        if t in _OWN:
            c: Any = self._own(v)
        elif t is np.ndarray:
            c = v.copy() if v.flags.writeable else v  # read-only: it cannot change in place
        elif t is tuple:
            c = v if all(type(x) in kept for x in v) else tuple(copy(x) for x in v)
        elif t is list:
            memo[key] = c = [x if type(x) in kept else copy(x) for x in v]
        elif t is dict or t is Counter:
            memo[key] = c = t()
            dict.update(c, v)  # Counter(v) would count them in Python
            for k, x in v.items():
                if type(x) not in kept:
                    c[k] = copy(x)
        elif t is deque:
            c = deque((copy(x) for x in v), v.maxlen)
        elif t is set:
            c = {copy(x) for x in v}
        elif t is np.random.Generator:
            self._generators.append((v, v.bit_generator.state))
            c = v
        elif _own_state(t, v):
            _OWN.add(t)
            c = self._own(v)
        elif isinstance(v, (dict, list, set, deque, bytearray, np.ndarray)):
            raise TypeError(f"a {t.__name__} in the simulation's state: Snapshot cannot copy it (add it here)")
        else:
            kept.add(t)  # configuration, enums, pymavlink, pyproj, records: not the simulation's to change
            c = v
        memo[key] = c
        return c

    def _own(self, v: Any) -> Any:
        self._memo[id(v)] = v  # restored in place (set first: a cycle back to it ends here)
        saved = dict(v.__dict__)
        kept, copy = _KEPT, self._copy
        for k, x in saved.items():
            if type(x) not in kept:
                saved[k] = copy(x)
        self._objects.append((v, saved))
        return v
