"""The architecture kept by a test (as ``test_core_purity.py`` keeps the core pure): no import circle among
the project's modules, and no module importing a package that stands above its own. Every import
statement counts — at the top, inside a function, under ``TYPE_CHECKING``. The order is written here
and in docs/architecture.md ("Layers")."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("uamcas_mav", "sim_vehicles")
#: lowest first: a package may import itself and what stands before it, nothing after it
LAYERS = (
    "uamcas_mav",  # the package's own __init__: its version
    "uamcas_mav.errors",
    "uamcas_mav.geo",
    "uamcas_mav.islands",
    "uamcas_mav.scenario",
    "uamcas_mav.core",
    "uamcas_mav.status_file",
    "uamcas_mav.mavlink",
    "uamcas_mav.mqtt",
    "uamcas_mav.daemon",
    "sim_vehicles",
    "uamcas_mav.encounters",
    "uamcas_mav.integrations",
    "uamcas_mav.peers",
    "uamcas_mav.ops",
    "uamcas_mav.runner",
    "uamcas_mav.campaign",
    "uamcas_mav.cli",
    "uamcas_mav.__main__",
)


def modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def imports(name: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The project's modules this one imports, anywhere in it."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, *([node.module] if node.module else [])])
            targets = [base, *(f"{base}.{a.name}" for a in node.names)]
        else:
            continue
        for t in targets:
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def layer(name: str) -> int:
    best = max((x for x in LAYERS if name == x or name.startswith(x + ".")), key=len)
    return LAYERS.index(best)


def graph() -> dict[str, set[str]]:
    known = modules()
    return {name: imports(name, path, known) for name, path in known.items()}


def test_every_module_has_a_layer() -> None:
    for name in modules():
        assert any(name == x or name.startswith(x + ".") for x in LAYERS), f"{name}: add its package to LAYERS"


def test_no_module_imports_a_package_above_its_own() -> None:
    upward = sorted(f"{a} -> {b}" for a, bs in graph().items() for b in bs if layer(b) > layer(a))
    assert upward == [], "\n".join(upward)


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The import circles (strongly connected components of more than one module), by Tarjan."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in list(edges):
        if v not in index:
            visit(v)
    return found


def test_no_import_circle() -> None:
    assert circles(graph()) == []


def test_the_check_sees_a_circle_and_an_upward_import(tmp_path) -> None:
    """The two checks on a made-up tree: they would fail where the code went wrong."""
    known = {"uamcas_mav.core.a": tmp_path / "a.py", "uamcas_mav.core.b": tmp_path / "b.py",
             "uamcas_mav.runner.c": tmp_path / "c.py"}  # fmt: skip
    known["uamcas_mav.core.a"].write_text("from uamcas_mav.core import b\nfrom uamcas_mav.runner.c import x\n")
    known["uamcas_mav.core.b"].write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                                          "    from uamcas_mav.core.a import y\n")  # fmt: skip
    known["uamcas_mav.runner.c"].write_text("def f():\n    from . import d\n")
    a = imports("uamcas_mav.core.a", known["uamcas_mav.core.a"], known)
    b = imports("uamcas_mav.core.b", known["uamcas_mav.core.b"], known)
    assert a == {"uamcas_mav.core.b", "uamcas_mav.runner.c"} and b == {"uamcas_mav.core.a"}
    assert layer("uamcas_mav.runner.c") > layer("uamcas_mav.core.a")
    edges = {"uamcas_mav.core.a": a, "uamcas_mav.core.b": b, "uamcas_mav.runner.c": set()}
    assert circles(edges) == [["uamcas_mav.core.a", "uamcas_mav.core.b"]]  # the TYPE_CHECKING import counts
    assert circles({**edges, "uamcas_mav.core.b": set()}) == []
