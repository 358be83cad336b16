"""A campaign's result files: ``results.json`` (every row, events included) and ``results.csv``
(one line per flight, the scalar keys). Written the same way every time: a re-run with the same
inputs gives byte-identical files."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

#: the scalar columns of results.csv, in this order
COLUMNS = (
    "scenario", "scenario_file", "kind", "spec_row", "configuration", "cas", "mode", "seed", "hover_timeout_s", "route",
    "destination", "ground_delay_s", "flight_time_s", "air_delay_s", "total_delay_s", "cpa_m",
    "cpa_horizontal_m", "cpa_vertical_m", "cpa_time_s", "collision", "warning_entered", "hover_time_s",
    "path_length_m", "energy_kwh", "manoeuvres",
)  # fmt: skip

#: event actions that are manoeuvres (the decision tree's outputs), by their first word
MANOEUVRES = ("DepartOnRoute", "HoldOnGround", "Postpone", "Hover", "DescendAndHover", "TurnTo",
              "ParallelOffset", "DivertTo", "ResumeRoute", "Continue")  # fmt: skip


def manoeuvre_sequence(events: list[dict[str, Any]]) -> list[str]:
    """The manoeuvres a flight executed, by name, in order (in-process and daemon events alike)."""
    out = []
    for e in events:
        word = str(e.get("action", "")).split(" ", 1)[0]
        word = "Continue" if word == "continue" else word
        if word in MANOEUVRES:
            out.append(word)
    return out


def with_summary(row: dict[str, Any]) -> dict[str, Any]:
    return {**row, "manoeuvres": " > ".join(manoeuvre_sequence(row.get("events", [])))}


def write_results(rows: list[dict[str, Any]], out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    rows = [with_summary(r) for r in rows]
    (out / "results.json").write_text(json.dumps(rows, indent=1, sort_keys=True, default=_plain) + "\n")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in rows:
        w.writerow([_cell(r.get(k)) for k in COLUMNS])
    (out / "results.csv").write_text(buf.getvalue())


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)


def _plain(v: Any) -> Any:
    if isinstance(v, Path):
        return v.as_posix()
    raise TypeError(f"not JSON: {type(v).__name__}")
