"""``uamcas plot RUN_DIR`` (also ``uamcas run --plot``): one flight to look at rather than read.

``flight.png``: the plan view — the ownship's path, each intruder's, the envelopes (caution,
warning, collision) drawn around the ownship where each avoidance phase began, the CPA marked —
and the separation to the nearest intruder over time against the envelopes' radii and half-heights.
``flight.kml``: the same paths in 3-D (absolute altitude), the phase changes and the CPA as
placemarks, for Google Earth or QGroundControl's plan view. Both from the run folder's truth
(``truth.jsonl``), the daemon's events (``daemon/events.jsonl``) and ``run.json`` (which scenario,
which configuration), as ``uamcas run --workdir`` leaves them.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from uamcas_mav.errors import UamcasError
from uamcas_mav.islands import Islands, load_islands

AVOIDING = ("tactical", "emergency")  # phases whose start is an alert worth drawing the envelopes at
COLOURS = {"caution": "#e6a700", "warning": "#e06000", "collision": "#c00000"}
_PNG = {"Software": None}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plot", help="a PNG and a KML of one flight (a uamcas run --workdir folder)")
    p.add_argument("run_dir", type=Path)
    p.add_argument("--out", type=Path, default=None, help="where to write flight.png / flight.kml (default: RUN_DIR)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    png, kml = plot_run(args.run_dir, load_islands(), args.out)
    print(f"wrote {png}\nwrote {kml}")
    return 0


def load_run(run_dir: Path) -> tuple[dict[str, Any], np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
    """run.json, the truth as arrays (t (n,), own (n, 3), intruders (n, k, 3)) and the daemon's events."""
    meta_path, truth_path = run_dir / "run.json", run_dir / "truth.jsonl"
    for p in (meta_path, truth_path):
        if not p.exists():
            raise UamcasError(f"{run_dir}: no {p.name} (a folder from uamcas run --workdir)")
    meta = json.loads(meta_path.read_text())
    rows = [json.loads(line) for line in truth_path.read_text().splitlines() if line.strip()]
    if not rows:
        raise UamcasError(f"{truth_path}: empty")
    t = np.array([r["t_s"] for r in rows])
    own = np.array([r["own"] for r in rows], dtype=float)
    k = max(len(r["intruders"]) for r in rows)
    intr = np.full((len(rows), k, 3), np.nan)
    for i, r in enumerate(rows):
        if r["intruders"]:
            intr[i, : len(r["intruders"])] = r["intruders"]
    ev_path = run_dir / "daemon" / "events.jsonl"
    events = [json.loads(line) for line in ev_path.read_text().splitlines()] if ev_path.exists() else []
    return meta, t, own, intr, events


def plot_run(run_dir: Path, islands: Islands, out: Path | None = None) -> tuple[Path, Path]:
    meta, t, own, intr, events = load_run(run_dir)
    out = out or run_dir
    out.mkdir(parents=True, exist_ok=True)
    env = islands.configurations[meta["configuration"]].envelope
    rel = intr - own[:, None, :]
    h = np.hypot(rel[..., 0], rel[..., 1])
    v = rel[..., 2]
    d = np.where(np.isnan(h), np.inf, np.hypot(h, v))
    nearest = np.argmin(d, axis=1) if d.shape[1] else np.zeros(len(t), int)
    has = d.shape[1] > 0 and np.isfinite(d).any()
    cpa_i = int(np.unravel_index(np.argmin(d), d.shape)[0]) if has else None
    cpa_k = int(nearest[cpa_i]) if cpa_i is not None else None
    alerts = [e for e in events if e["action"].startswith("phase ") and e["phase"] in AVOIDING]

    fig, (plan, sep) = plt.subplots(1, 2, figsize=(14, 6.2))
    km = 1e-3
    plan.plot(own[:, 0] * km, own[:, 1] * km, color="#1f4e9c", lw=1.6, label="ownship")
    for k in range(intr.shape[1]):
        plan.plot(intr[:, k, 0] * km, intr[:, k, 1] * km, color="#777777", lw=0.9, ls="--",
                  label="intruders" if k == 0 else None)  # fmt: skip
    for e in alerts:
        i = min(int(np.searchsorted(t, e["t_s"])), len(t) - 1)
        for name, radius in (("caution", env.caution_m), ("warning", env.warning_m), ("collision", env.collision_m)):
            label = f"{name} envelope" if e is alerts[0] else None
            plan.add_patch(plt.Circle((own[i, 0] * km, own[i, 1] * km), radius * km, fill=False, lw=0.8,
                                      color=COLOURS[name], label=label))  # fmt: skip
        plan.annotate(f"{e['phase']} t={e['t_s']:.0f} s", (own[i, 0] * km, own[i, 1] * km), fontsize=8,
                      xytext=(6, 6), textcoords="offset points")  # fmt: skip
    if cpa_i is not None and cpa_k is not None:
        plan.plot(*(own[cpa_i, :2] * km), "o", color="#1f4e9c", ms=6)
        plan.plot(*(intr[cpa_i, cpa_k, :2] * km), "x", color="#c00000", ms=8,
                  label=f"CPA {d[cpa_i, cpa_k]:.0f} m at t={t[cpa_i]:.0f} s")  # fmt: skip
    plan.set_aspect("equal", adjustable="datalim")
    plan.set(xlabel="east (km)", ylabel="north (km)", title=f"{meta['scenario_name']}, {meta['configuration']}")
    plan.legend(fontsize=8, loc="best")
    plan.grid(alpha=0.3)

    if has:
        rows = np.arange(len(t))
        hn, vn = h[rows, nearest], np.abs(v[rows, nearest])
        sep.plot(t, hn, color="#1f4e9c", label="horizontal to nearest intruder")
        sep.plot(t, vn, color="#2a9d3c", label="vertical to nearest intruder")
        for name, radius, half in (("caution", env.caution_m, env.caution_half_height_m),
                                   ("warning", env.warning_m, env.warning_half_height_m),
                                   ("collision", env.collision_m, env.collision_half_height_m)):  # fmt: skip
            sep.axhline(radius, color=COLOURS[name], lw=0.8, label=f"{name} radius / half-height")
            sep.axhline(half, color=COLOURS[name], lw=0.8, ls=":")
        if cpa_i is not None:
            sep.axvline(t[cpa_i], color="#c00000", lw=0.8, ls="--", label="CPA")
        sep.set_yscale("symlog", linthresh=10.0)
        sep.set_ylim(bottom=0.0)
    for e in alerts:
        sep.axvline(e["t_s"], color="#999999", lw=0.6)
    sep.set(xlabel="sim time (s)", ylabel="separation (m)", title="separation over time")
    sep.legend(fontsize=8, loc="upper right")
    sep.grid(alpha=0.3)
    fig.tight_layout()
    png = out / "flight.png"
    fig.savefig(png, dpi=110, metadata=_PNG)
    plt.close(fig)

    kml = out / "flight.kml"
    kml.write_text(_kml(islands, meta, t, own, intr, alerts, (cpa_i, cpa_k, d)))
    return png, kml


def _kml(islands: Islands, meta: dict[str, Any], t: np.ndarray, own: np.ndarray, intr: np.ndarray,
         alerts: list[dict[str, Any]], cpa: tuple[int | None, int | None, np.ndarray]) -> str:  # fmt: skip
    frame = islands.geography.frame

    def coords(xyz: np.ndarray) -> str:
        ok = np.isfinite(xyz).all(axis=1)
        lat, lon, alt = frame.to_geodetic(xyz[ok, 0], xyz[ok, 1], xyz[ok, 2])
        return " ".join(f"{lo:.7f},{la:.7f},{al:.1f}" for la, lo, al in zip(lat, lon, alt, strict=True))

    def line(name: str, style: str, xyz: np.ndarray) -> str:
        return (f"<Placemark><name>{escape(name)}</name><styleUrl>#{style}</styleUrl><LineString>"
                f"<altitudeMode>absolute</altitudeMode><coordinates>{coords(xyz)}</coordinates></LineString>"
                "</Placemark>")  # fmt: skip

    def point(name: str, xyz: np.ndarray) -> str:
        return (f"<Placemark><name>{escape(name)}</name><Point><altitudeMode>absolute</altitudeMode>"
                f"<coordinates>{coords(xyz[None, :])}</coordinates></Point></Placemark>")  # fmt: skip

    parts = [line("ownship", "own", own)]
    parts += [line(f"intruder {k + 1}", "intruder", intr[:, k]) for k in range(intr.shape[1])]
    for e in alerts:
        i = min(int(np.searchsorted(t, e["t_s"])), len(t) - 1)
        parts.append(point(f"{e['phase']} at t={e['t_s']:.0f} s: {e['detail']}", own[i]))
    i, k, d = cpa
    if i is not None and k is not None:
        parts.append(point(f"CPA {d[i, k]:.0f} m at t={t[i]:.0f} s (ownship)", own[i]))
        parts.append(point(f"CPA intruder {k + 1}", intr[i, k]))
    style = ('<Style id="own"><LineStyle><color>ff9c4e1f</color><width>3</width></LineStyle></Style>'
             '<Style id="intruder"><LineStyle><color>ff0000c0</color><width>2</width></LineStyle></Style>')  # fmt: skip
    name = escape(f"{meta['scenario_name']}, {meta['configuration']}")
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<kml xmlns="http://www.opengis.net/kml/2.2"><Document>'
            f"<name>{name}</name>{style}{''.join(parts)}</Document></kml>\n")  # fmt: skip
