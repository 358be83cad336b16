"""The campaign's figures as PNG (matplotlib, Agg, no timestamps: a re-run writes the same bytes).

Named after the paper's figures they redo: 7 ground delay, 8 CPA with vs without CAS, 9 predictable
vs unpredictable, 10 CPA per configuration, 11 flight time vs theoretical, 12 air delay per
scenario and configuration, 13 total delay; plus the hover time-out sweep when one was flown.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from uamcas_mav.campaign.report import PAIRS, VT, _Rows, theoretical_s
from uamcas_mav.islands import Islands

_PNG = {"Software": None}  # no version string either: the same bytes on every machine with this matplotlib


def write_figures(rows: list[dict[str, Any]], islands: Islands, out: Path) -> list[str]:
    out.mkdir(parents=True, exist_ok=True)
    R = _Rows(rows)
    made = []
    for name, draw in (
        ("fig07_ground_delay.png", _ground),
        ("fig08_cpa_with_without_cas.png", _cpa_cas),
        ("fig09_cpa_predictable_unpredictable.png", _cpa_pred),
        ("fig10_cpa_per_configuration.png", _cpa_configs),
        ("fig11_flight_time_vs_theoretical.png", lambda R, ax: _flight_time(R, ax, islands)),
        ("fig12_air_delay.png", lambda R, ax: _per_config(R, ax, "air_delay_s", "air delay D_A (s)")),
        ("fig13_total_delay.png", lambda R, ax: _per_config(R, ax, "total_delay_s", "total delay D_T (s)")),
        ("fig_hover_timeout_sweep.png", _sweep),
    ):
        fig, ax = plt.subplots(figsize=(9, 4.5), dpi=100)
        if draw(R, ax) is False:
            plt.close(fig)
            continue
        fig.tight_layout()
        fig.savefig(out / name, metadata=_PNG)
        plt.close(fig)
        made.append(name)
    return made


def _axes(ax: Any, x: Any, ticks: list[str], xlabel: str, ylabel: str, title: str, legend: bool = True) -> bool:
    ax.set_xticks(x, ticks)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if legend:
        ax.legend(fontsize=8)
    return True


def _ground(R: _Rows, ax: Any) -> bool:
    names = R.named("ground")
    if not names:
        return False
    c = R.configs[0]
    vals, labels = [], []
    for n in names:
        r = R.get("ground", None, c, True, name=n)
        vals.append(np.nan if r is None or r["ground_delay_s"] is None else r["ground_delay_s"])
        labels.append(n.removeprefix("ground_"))
    x = np.arange(len(names))
    ax.bar(x, np.nan_to_num(vals, nan=0.0), color=["C0" if np.isfinite(v) else "C3" for v in vals])
    for i, v in enumerate(vals):
        ax.text(i, (0 if not np.isfinite(v) else v) + 10, "postponed" if not np.isfinite(v) else f"{v:.0f} s",
                ha="center")  # fmt: skip
    ax.set_xticks(x, labels, rotation=20, ha="right")
    ax.set_ylabel("ground delay D_G (s)")
    ax.set_title("Delay at the take-off vertiport V1 (Table 3)")
    return True


def _airborne_vt(R: _Rows) -> tuple[list[int], str]:
    return R.airborne_rows(), VT if VT in R.configs else R.configs[0]


def _cpa_cas(R: _Rows, ax: Any) -> bool:
    rows, c = _airborne_vt(R)
    if not rows:
        return False
    on = [(R.get("airborne", n, c, True) or {}).get("cpa_m") or np.nan for n in rows]
    off = [(R.get("airborne", n, c, False) or {}).get("cpa_m") or np.nan for n in rows]
    x = np.arange(len(rows))
    ax.bar(x - 0.2, on, 0.4, label="with UAM-CAS")
    ax.bar(x + 0.2, np.maximum(off, 0.1), 0.4, label="without")
    ax.axhline(152.0, color="C3", lw=1, ls="--", label="collision envelope (152 m)")
    ax.set_yscale("log")
    return _axes(ax, x, [str(n) for n in rows], "scenario", "CPA (m)",
                 f"Closest point of approach with and without UAM-CAS ({c})")  # fmt: skip


def _cpa_pred(R: _Rows, ax: Any) -> bool:
    _, c = _airborne_vt(R)
    pairs = [(a, b) for a, b in PAIRS if R.get("airborne", a, c, True) and R.get("airborne", b, c, True)]
    if not pairs:
        return False
    x = np.arange(len(pairs))
    ax.bar(x - 0.2, [R.get("airborne", a, c, True)["cpa_m"] for a, _ in pairs], 0.4, label="predictable")  # type: ignore[index]
    ax.bar(x + 0.2, [R.get("airborne", b, c, True)["cpa_m"] for _, b in pairs], 0.4, label="unpredictable")  # type: ignore[index]
    return _axes(ax, x, [f"{a} / {b}" for a, b in pairs], "scenario pair", "CPA with UAM-CAS (m)",
                 f"Predictable vs unpredictable intruders ({c})")  # fmt: skip


def _cpa_configs(R: _Rows, ax: Any) -> bool:
    return _per_config(R, ax, "cpa_m", "CPA with UAM-CAS (m)", log=True)


def _per_config(R: _Rows, ax: Any, key: str, label: str, log: bool = False) -> bool:
    rows = R.airborne_rows()
    if not rows:
        return False
    x = np.arange(len(rows))
    w = 0.8 / max(1, len(R.configs))
    for i, c in enumerate(R.configs):
        v = [(R.get("airborne", n, c, True) or {}).get(key) for n in rows]
        ax.bar(x - 0.4 + w / 2 + i * w, [np.nan if a is None else a for a in v], w, label=c)
    if log:
        ax.set_yscale("log")
    else:
        ax.axhline(0.0, color="k", lw=0.5)
    return _axes(ax, x, [str(n) for n in rows], "scenario", label, label + " per scenario and configuration")


def _flight_time(R: _Rows, ax: Any, islands: Islands) -> bool:
    rows, c = _airborne_vt(R)
    if not rows:
        return False
    ts, theo = [], []
    for n in rows:
        r = R.get("airborne", n, c, True) or {}
        ts.append(r.get("flight_time_s") or np.nan)
        route = r.get("route") or "route1"
        theo.append(theoretical_s(islands, route, c)["total_s"])
    x = np.arange(len(rows))
    ax.bar(x, ts, 0.6, label="simulated T_S (with UAM-CAS)")
    ax.plot(x, theo, "k_", ms=25, mew=2, label="theoretical (Table 1 method, route flown)")
    return _axes(ax, x, [str(n) for n in rows], "scenario", "flight time (s)",
                 f"Simulated vs theoretical flight time ({c})")  # fmt: skip


def _sweep(R: _Rows, ax: Any) -> bool:
    if not R.sweep:
        return False
    keys = sorted({(r["scenario"], r["configuration"]) for r in R.sweep})
    for s, c in keys:
        pts = sorted((r["hover_timeout_s"], r["air_delay_s"]) for r in R.sweep
                     if r["scenario"] == s and r["configuration"] == c and r["air_delay_s"] is not None)  # fmt: skip
        if pts:
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=f"{s.split('_')[0]} {c}")
    ax.set_xlabel("hover time-out (s)")
    ax.set_ylabel("air delay D_A (s)")
    ax.set_title("Hover time-out: air delay")
    ax.legend(fontsize=7, ncol=2)
    return True
