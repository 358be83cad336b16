"""Intruder trajectories from CSV files (SPEC Island 3), interpolated in time.

Columns (header row required, SI units): ``t_s, lat_deg, lon_deg, alt_m`` — ``alt_m`` above the
take-off vertiport — and optionally ``ve_m_s, vn_m_s, vu_m_s``. Times must increase. Between
rows the position is interpolated linearly; without velocity columns the velocity is the
slope of that segment. Before the first row the intruder does not exist; after the last it
keeps its last velocity.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from uamcas_mav.errors import ConfigError
from uamcas_mav.geo.frame import Frame

REQUIRED = ("t_s", "lat_deg", "lon_deg", "alt_m")
OPTIONAL = ("ve_m_s", "vn_m_s", "vu_m_s")


@dataclass(frozen=True)
class Trajectory:
    t_s: NDArray[np.float64]
    xyz_m: NDArray[np.float64]  # (n, 3) in the mission frame
    vel_m_s: NDArray[np.float64]  # (n, 3)

    def at(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if t >= self.t_s[-1]:
            return self.xyz_m[-1] + self.vel_m_s[-1] * (t - self.t_s[-1]), self.vel_m_s[-1].copy()
        k = int(np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, len(self.t_s) - 2))
        f = (t - self.t_s[k]) / (self.t_s[k + 1] - self.t_s[k])
        pos = self.xyz_m[k] + f * (self.xyz_m[k + 1] - self.xyz_m[k])
        return pos, self.vel_m_s[k].copy()


def load_trajectory(path: Path, frame: Frame, time_offset_s: float = 0.0) -> Trajectory:
    name = str(path)
    try:
        with path.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
    except FileNotFoundError as exc:
        raise ConfigError(name, "-", "trajectory file not found") from exc
    if not rows:
        raise ConfigError(name, "-", "no rows")
    header = set(rows[0])
    missing = [c for c in REQUIRED if c not in header]
    unknown = sorted(header - set(REQUIRED) - set(OPTIONAL))
    if missing:
        raise ConfigError(name, missing[0], "missing column")
    if unknown:
        raise ConfigError(name, unknown[0], f"unknown column (known: {', '.join(REQUIRED + OPTIONAL)})")
    cols = [c for c in REQUIRED + OPTIONAL if c in header]
    try:
        data = np.array([[float(r[c]) for c in cols] for r in rows])
    except (TypeError, ValueError) as exc:
        raise ConfigError(name, "-", f"not a number: {exc}") from exc
    if not np.isfinite(data).all():
        raise ConfigError(name, "-", "NaN or infinite value")
    t = data[:, 0] + time_offset_s
    if len(t) < 2 or not (np.diff(t) > 0).all():
        raise ConfigError(name, "t_s", "need at least two rows with increasing times")
    x, y, _ = frame.to_local(data[:, 1], data[:, 2], 0.0)
    xyz = np.column_stack([x, y, data[:, 3]])
    if "ve_m_s" in header:
        vel = data[:, [cols.index(c) for c in OPTIONAL]] if all(c in header for c in OPTIONAL) else None
        if vel is None:
            raise ConfigError(name, "ve_m_s", "give all three velocity columns or none")
    else:
        seg = np.diff(xyz, axis=0) / np.diff(t)[:, None]
        vel = np.vstack([seg, seg[-1:]])
    return Trajectory(t, xyz, vel)
