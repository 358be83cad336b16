"""Closest point of approach, vectorised over tracks, with a scalar reference implementation.

Both aircraft are extrapolated at constant velocity. Time of CPA is clipped to [0, horizon]: a
pair that is already diverging has its CPA now. Zero relative velocity means the range never
changes, so the CPA is now (t = 0), not a division by zero.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

EPS_V2 = 1e-12  # (m/s)^2 below which relative velocity counts as zero


class Cpa(NamedTuple):
    """CPA of each intruder relative to the ownship (arrays, one entry per intruder)."""

    t_s: NDArray[np.float64]
    distance_m: NDArray[np.float64]
    horizontal_m: NDArray[np.float64]
    vertical_m: NDArray[np.float64]


class CpaScalar(NamedTuple):
    t_s: float
    distance_m: float
    horizontal_m: float
    vertical_m: float


def cpa(
    rel_pos: NDArray[np.float64], rel_vel: NDArray[np.float64], horizon_s: float | NDArray[np.float64] = math.inf
) -> Cpa:
    """CPA for relative positions and velocities (intruder minus ownship), shape (n, 3), ENU metres; the
    horizon one for all, or one a pair (shape (n,): a flight's truth, interval by interval)."""
    v2 = np.einsum("ij,ij->i", rel_vel, rel_vel)
    pv = np.einsum("ij,ij->i", rel_pos, rel_vel)
    moving = v2 > EPS_V2
    t = np.where(moving, -pv / np.where(moving, v2, 1.0), 0.0)
    t = np.minimum(np.maximum(t, 0.0), horizon_s)  # np.clip, at a third of its call cost
    at = rel_pos + rel_vel * t[:, None]
    horizontal = np.hypot(at[:, 0], at[:, 1])
    vertical = np.abs(at[:, 2])
    return Cpa(t, np.hypot(horizontal, vertical), horizontal, vertical)


def cpa_scalar(
    rel_pos: tuple[float, float, float], rel_vel: tuple[float, float, float], horizon_s: float = math.inf
) -> CpaScalar:
    """:func:`cpa` for one pair, in plain Python: the tests' reference for the kernel, and the fast path
    for a single intruder (a few float operations beat a dozen array calls)."""
    px, py, pz = rel_pos
    vx, vy, vz = rel_vel
    v2 = vx * vx + vy * vy + vz * vz
    t = 0.0 if v2 <= EPS_V2 else -(px * vx + py * vy + pz * vz) / v2
    t = min(max(t, 0.0), horizon_s)
    x, y, z = px + vx * t, py + vy * t, pz + vz * t
    h = math.hypot(x, y)
    return CpaScalar(t, math.sqrt(h * h + z * z), h, abs(z))
