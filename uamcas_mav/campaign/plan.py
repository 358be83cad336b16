"""Which flights a campaign flies: scenario files x configurations x CAS on/off x hover time-outs."""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass
from pathlib import Path

from uamcas_mav.errors import UamcasError

#: the shipped scenario folder (beside the package, in the repository)
SCENARIO_ROOT = Path(__file__).resolve().parents[2] / "scenarios"


@dataclass(frozen=True, order=True)
class Flight:
    scenario: str  # a path, as given
    configuration: str
    cas: bool
    hover_timeout_s: float | None = None
    seed: int = 0
    envelope: str = "concentric"  # or "intersecting" (forward flight; docs/campaign.md)

    @property
    def key(self) -> tuple[str, str, bool, float, str, int]:
        """Sort key: the same flights always come out in the same order."""
        ht = -1.0 if self.hover_timeout_s is None else self.hover_timeout_s
        return (Path(self.scenario).stem, self.configuration, not self.cas, ht, self.envelope, self.seed)


def find_scenarios(root: Path = SCENARIO_ROOT, pattern: str = "*") -> list[Path]:
    """Scenario files under ``root`` whose path relative to it (e.g. ``airborne/05_*.toml``) or name
    matches ``pattern``; sorted, so that a campaign is the same whatever the file system lists."""
    files = sorted(p for p in root.rglob("*.toml"))
    chosen = [
        p for p in files if fnmatch.fnmatch(p.relative_to(root).as_posix(), pattern) or fnmatch.fnmatch(p.name, pattern)
    ]
    if not chosen:
        raise UamcasError(f"no scenario under {root} matches {pattern!r}")
    return chosen


def plan_flights(
    scenarios: list[Path],
    configurations: list[str],
    *,
    cas: tuple[bool, ...] = (True, False),
    hover_timeouts: tuple[float | None, ...] = (None,),
    envelopes: tuple[str, ...] = ("concentric",),
    seed: int = 0,
) -> list[Flight]:
    """Every combination. A hover time-out or an envelope shape changes only flights with CAS
    (without it nobody hovers, and no envelope is looked at)."""
    flights = {
        Flight(str(s), c, on, ht if on else None, seed, e if on else "concentric")
        for s in scenarios
        for c in configurations
        for on in cas
        for ht in hover_timeouts
        for e in envelopes
        if ht is None or e == envelopes[0]  # a sweep with the first shape only
    }
    return sorted(flights, key=lambda f: f.key)
