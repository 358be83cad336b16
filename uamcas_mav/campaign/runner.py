"""Flying a campaign's flights: in process (the fast path) or over MAVLink (SITL + daemon, lockstep),
in parallel worker processes, with a progress bar.

Each flight gives one result row: the JSON result of docs/daemon.md plus ``hover_timeout_s`` and
the energy proxy. Rows come back in plan order whatever order the workers finish in, so the same
plan gives the same files.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import shutil
import tempfile
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

from tqdm import tqdm

from sim_vehicles.placement import References
from uamcas_mav.campaign.plan import SCENARIO_ROOT, Flight
from uamcas_mav.islands import DATA_DIR, Islands, load_islands
from uamcas_mav.runner.cpu import pin_worker
from uamcas_mav.scenario import load_scenario

Mode = Literal["inprocess", "mavlink"]


#: the intersecting shape's second circle, in radii ahead (docs/campaign.md)
FORWARD_SHIFT = 0.5


@lru_cache(maxsize=8)
def _islands(hover_timeout_s: float | None, envelope: str = "concentric") -> Islands:
    """The shipped islands with the campaign's hover time-out and forward-flight envelope shape (one
    load per worker and value)."""
    base = load_islands()
    airborne = dataclasses.replace(base.manoeuvres.airborne, hover_timeout_s=hover_timeout_s)
    islands = dataclasses.replace(base, manoeuvres=dataclasses.replace(base.manoeuvres, airborne=airborne))
    if envelope == "concentric":
        return islands
    shift = FORWARD_SHIFT if envelope == "intersecting" else 0.0
    configs = islands.configurations
    by_name = {n: dataclasses.replace(c, envelope=dataclasses.replace(c.envelope, shape=envelope, forward_shift=shift))
               for n, c in configs.by_name.items()}  # fmt: skip
    return dataclasses.replace(islands, configurations=dataclasses.replace(configs, by_name=by_name))


#: reference flights per hover time-out, kept for the worker's life (each is a whole flight to simulate)
_REFERENCES: dict[tuple[float | None, str], References] = {}


def fly(flight: Flight, mode: Mode = "inprocess") -> dict[str, Any]:
    """One flight -> its result row."""
    islands = _islands(flight.hover_timeout_s, flight.envelope)
    scenario = load_scenario(flight.scenario, islands)
    if mode == "inprocess":
        from uamcas_mav.runner.inprocess import fly as fly_fast

        result = fly_fast(
            islands,
            scenario,
            flight.configuration,
            cas=flight.cas,
            seed=flight.seed,
            references=_REFERENCES.setdefault((flight.hover_timeout_s, flight.envelope), {}),
        ).to_json()
    else:
        from uamcas_mav.runner.run import fly as fly_mavlink

        with tempfile.TemporaryDirectory(prefix="uamcas-campaign-") as tmp:
            data = None
            if flight.hover_timeout_s is not None or flight.envelope != "concentric":  # the daemon reads files
                data = Path(tmp) / "islands"
                _write_islands(data, flight.hover_timeout_s, flight.envelope)
            result = fly_mavlink(
                islands, Path(flight.scenario), flight.configuration, cas=flight.cas, seed=flight.seed,
                workdir=Path(tmp) / "run", islands_dir=data,
            )  # fmt: skip
    result["hover_timeout_s"] = flight.hover_timeout_s
    result["envelope"] = flight.envelope
    result["kind"], result["spec_row"] = scenario.kind, scenario.spec_row
    result["scenario_file"] = _shown(Path(flight.scenario))
    return result


def _shown(path: Path) -> str:
    """A shipped scenario as ``scenarios/...`` (the same in every checkout), any other as given."""
    try:
        return path.resolve().relative_to(SCENARIO_ROOT.parent).as_posix()
    except ValueError:
        return path.as_posix()


def _write_islands(folder: Path, hover_timeout_s: float | None, envelope: str) -> None:
    folder.mkdir(parents=True)
    for f in DATA_DIR.glob("*.toml"):
        shutil.copy(f, folder / f.name)
    if hover_timeout_s is not None:
        _edit(folder / "manoeuvres.toml", "hover_timeout_s", f"hover_timeout_s = {hover_timeout_s!r}")
    if envelope != "concentric":
        _edit(folder / "configurations.toml", "shape", f'shape = "{envelope}"\nforward_shift = {FORWARD_SHIFT!r}')


def _edit(path: Path, key: str, replacement: str) -> None:
    lines = [replacement if line.split("=")[0].strip() == key else line for line in path.read_text().splitlines()]
    path.write_text("\n".join(lines) + "\n")


def _fly_star(args: tuple[Flight, Mode]) -> dict[str, Any]:
    return fly(*args)


def fly_all(
    flights: list[Flight], *, mode: Mode = "inprocess", jobs: int = 1, progress: bool = True
) -> list[dict[str, Any]]:
    """Every flight, ``jobs`` at a time; results in plan order."""
    bar = tqdm(total=len(flights), desc=f"campaign ({mode})", unit="flight", disable=not progress)
    try:
        results = list(_each(flights, mode, jobs, bar.update))
    finally:
        bar.close()
    return results


def _each(flights: list[Flight], mode: Mode, jobs: int, tick: Callable[[int], Any]) -> Iterator[dict[str, Any]]:
    if jobs <= 1:
        for f in flights:
            yield fly(f, mode)
            tick(1)
        return
    # mavlink mode: each worker's lockstep pair on a processor of its own (runner/cpu.py)
    pin = {"initializer": pin_worker, "initargs": (multiprocessing.Value("i", 0),)} if mode == "mavlink" else {}
    with ProcessPoolExecutor(max_workers=jobs, **pin) as pool:
        for r in pool.map(_fly_star, [(f, mode) for f in flights], chunksize=1):
            yield r
            tick(1)
