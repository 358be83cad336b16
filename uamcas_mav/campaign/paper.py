"""The seed paper's published figures (``data/paper.toml``), read strictly, to compare with."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from uamcas_mav.islands import DATA_DIR
from uamcas_mav.islands.reader import Table, load_toml


@dataclass(frozen=True)
class Paper:
    cruise_m: dict[str, float]  # Table 1: horizontal cruise per route
    climb_m: float
    descent_m: float
    cruise_m_s: float
    climb_m_s: float
    descent_m_s: float
    total_s: dict[str, float]  # Table 1: theoretical total per route
    ground_outcomes: tuple[str, ...]  # Table 3
    ground_delays_s: tuple[float, ...]  # Table 3; math.inf for postponed
    d_a_s: tuple[float, ...]  # Table 4, scenarios 1..14 (vectored thrust)
    d_g_max_s: tuple[float, ...]


def load_paper(path: Path | None = None) -> Paper:
    path = path or DATA_DIR / "paper.toml"
    root = Table(load_toml(path), str(path))
    t1, t3, t4 = root.table("table1"), root.table("table3"), root.table("table4")
    paper = Paper(
        cruise_m={"route1": t1.float("route1_cruise_m"), "route2": t1.float("route2_cruise_m")},
        climb_m=t1.float("climb_m"),
        descent_m=t1.float("descent_m"),
        cruise_m_s=t1.float("cruise_m_s"),
        climb_m_s=t1.float("climb_m_s"),
        descent_m_s=t1.float("descent_m_s"),
        total_s={"route1": t1.float("route1_total_s"), "route2": t1.float("route2_total_s")},
        ground_outcomes=tuple(t3.str_list("outcomes")),
        ground_delays_s=tuple(math.inf if d < 0 else d for d in t3.float_list("delays_s", length=5)),
        d_a_s=tuple(t4.float_list("d_a_s", length=14)),
        d_g_max_s=tuple(t4.float_list("d_g_max_s", length=14)),
    )
    for t in (t1, t3, t4):
        t.done()
    root.done()
    return paper
