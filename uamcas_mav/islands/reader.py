"""Strict reading of TOML tables: every key known, every value typed and ranged.

A bad data file must fail with one message that names the file, the key (dotted path) and
the reason. Units are part of key names (``cruise_m_s``); a key whose stem matches an expected
key but whose unit suffix differs is reported as a wrong unit, not just as unknown.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from uamcas_mav.errors import ConfigError

_UNIT_SUFFIXES = ("_m_s2", "_m_s", "_deg_s", "_deg", "_rad", "_m", "_s", "_ft", "_kt", "_km", "_fpm")


def _stem(key: str) -> str:
    for suffix in _UNIT_SUFFIXES:
        if key.endswith(suffix):
            return key[: -len(suffix)]
    return key


def load_toml(path: Path) -> dict[str, Any]:
    """Parse a TOML file, turning syntax errors into a ConfigError that names the file."""
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError as exc:
        raise ConfigError(str(path), "-", "file not found") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), "-", f"not valid TOML ({exc})") from exc


class Table:
    """A view of one TOML table that records which keys were read.

    Call :meth:`done` after reading: any key left over is unknown and raises.
    """

    def __init__(self, data: Any, file: str, path: str = "") -> None:
        if not isinstance(data, dict):
            raise ConfigError(file, path or "-", f"expected a table, got {type(data).__name__}")
        self._data = data
        self.file = file
        self.path = path
        self._seen: set[str] = set()

    def _key(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def error(self, key: str, reason: str) -> ConfigError:
        return ConfigError(self.file, self._key(key), reason)

    def has(self, key: str) -> bool:
        return key in self._data

    def names(self) -> list[str]:
        return list(self._data)

    def _get(self, key: str, default: Any, required: bool) -> Any:
        self._seen.add(key)
        if key not in self._data:
            if required:
                for other in self._data:
                    if other != key and _stem(other) == _stem(key):
                        raise self.error(other, f"wrong unit: expected {key!r}")
                raise self.error(key, "missing required field")
            return default
        return self._data[key]

    def float(
        self,
        key: str,
        *,
        default: float | None = None,
        required: bool = True,
        min: float | None = None,
        max: float | None = None,
        exclusive_min: bool = False,
    ) -> float:
        value = self._get(key, default, required and default is None)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.error(key, f"must be finite, got {value}")
        if min is not None and (value < min or (exclusive_min and value == min)):
            op = ">" if exclusive_min else ">="
            raise self.error(key, f"out of range: {value} (must be {op} {min})")
        if max is not None and value > max:
            raise self.error(key, f"out of range: {value} (must be <= {max})")
        return value

    def optional_float(self, key: str, *, min: float | None = None, exclusive_min: bool = False) -> float | None:
        """A number or the string "none" (e.g. hover time-out = none)."""
        value = self._get(key, "none", False)
        if value == "none":
            return None
        return self.float(key, min=min, exclusive_min=exclusive_min)

    def int(self, key: str, *, default: int | None = None, min: int | None = None) -> int:
        value = self._get(key, default, default is None)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"expected an integer, got {value!r}")
        if min is not None and value < min:
            raise self.error(key, f"out of range: {value} (must be >= {min})")
        return value

    def bool(self, key: str, *, default: bool | None = None) -> bool:
        value = self._get(key, default, default is None)
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {value!r}")
        return value

    def str(self, key: str, *, default: str | None = None, choices: tuple[str, ...] | None = None) -> str:
        value = self._get(key, default, default is None)
        if not isinstance(value, str):
            raise self.error(key, f"expected a string, got {value!r}")
        if choices is not None and value not in choices:
            raise self.error(key, f"unknown value {value!r} (one of {', '.join(choices)})")
        return value

    def table(self, key: str, *, required: bool = True) -> Table:
        value = self._get(key, {}, required)
        return Table(value, self.file, self._key(key))

    def tables(self, key: str) -> Iterator[tuple[str, Table]]:
        """The sub-tables of a table of tables (``[configurations.multicopter]``), in file order."""
        parent = self.table(key)
        for name in parent.names():
            yield name, parent.table(name)
        parent.done()

    def array_of_tables(self, key: str, *, required: bool = True) -> list[Table]:
        value = self._get(key, [], required)
        if not isinstance(value, list):
            raise self.error(key, "expected an array of tables ([[...]])")
        return [Table(item, self.file, f"{self._key(key)}[{i}]") for i, item in enumerate(value)]

    def float_pair(self, key: str) -> tuple[float, float]:
        value = self._get(key, None, True)
        if (
            not isinstance(value, list)
            or len(value) != 2
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        ):
            raise self.error(key, f"expected [lat_deg, lon_deg], got {value!r}")
        return float(value[0]), float(value[1])

    def float_list(self, key: str, *, length: int | None = None) -> list[float]:
        value = self._get(key, None, True)
        if (
            not isinstance(value, list)
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
            or (length is not None and len(value) != length)
        ):
            n = "" if length is None else f"{length} "
            raise self.error(key, f"expected a list of {n}numbers, got {value!r}")
        return [float(v) for v in value]

    def str_list(self, key: str) -> list[str]:
        value = self._get(key, None, True)
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise self.error(key, f"expected a list of strings, got {value!r}")
        return list(value)

    def done(self, expected: tuple[str, ...] = ()) -> None:
        """Raise for the first key that was not read, naming a likely wrong unit."""
        for key in self._data:
            if key in self._seen:
                continue
            known = sorted(self._seen | set(expected))
            for candidate in known:
                if _stem(candidate) == _stem(key) and candidate != key:
                    raise self.error(key, f"wrong unit: expected {candidate!r}")
            raise self.error(key, f"unknown key (known: {', '.join(known) or 'none'})")
