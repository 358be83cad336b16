"""The decision core is pure: no sockets, no asyncio or MAVLink/MQTT libraries, no wall clock."""

from __future__ import annotations

import ast
import importlib
import pkgutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

import uamcas_mav.core
import uamcas_mav.geo

FORBIDDEN_MODULES = {
    "asyncio",
    "socket",
    "aiomqtt",
    "mavsdk",
    "pymavlink",
    "time",
    "datetime",
    "threading",
    "selectors",
    "random",
    "os",
}
FORBIDDEN_CALLS = {"open", "print", "input"}
PACKAGES = (uamcas_mav.core, uamcas_mav.geo)


def core_modules() -> list[str]:
    names = []
    for pkg in PACKAGES:
        names.append(pkg.__name__)
        names += [m.name for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + ".")]
    return names


@pytest.mark.parametrize("name", core_modules())
def test_core_module_imports_nothing_impure(name: str) -> None:
    module = importlib.import_module(name)
    tree = ast.parse(Path(module.__file__).read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots = {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            roots = {(node.module or "").split(".")[0]}
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            assert node.func.id not in FORBIDDEN_CALLS, f"{name}: calls {node.func.id}()"
            continue
        else:
            continue
        assert not roots & FORBIDDEN_MODULES, f"{name} imports {roots & FORBIDDEN_MODULES}"


def test_core_pulls_in_no_io_library_transitively() -> None:
    # pyproj itself imports socket/ssl (for network grids), so those are checked statically above;
    # here: importing the core must not bring asyncio, MQTT or MAVLink in through anything.
    blocked = ["asyncio", "aiomqtt", "mavsdk", "pymavlink"]
    code = (
        "import sys\n"
        f"for m in {blocked!r}: sys.modules[m] = None\n"
        f"import importlib\nfor m in {core_modules()!r}: importlib.import_module(m)\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_engine_never_reads_the_wall_clock(islands, monkeypatch) -> None:
    from tests.test_airborne_table import ROWS, fly_row

    def boom(*_a, **_k):
        raise AssertionError("the decision core read the wall clock")

    for fn in ("time", "monotonic", "perf_counter", "time_ns", "monotonic_ns", "perf_counter_ns"):
        monkeypatch.setattr(time, fn, boom)
    _, log = fly_row(islands, ROWS[5], "vectored_thrust")  # row 6: tactical, emergency, diversion
    assert log.first_time("diverting") is not None
