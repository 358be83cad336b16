"""Distance from points to a polyline in the mission frame, vectorised over points and segments."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray


def distance_to_polyline(points_xy: NDArray[np.float64], poly_xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """Shortest horizontal distance of each point (shape (..., 2)) to the polyline (shape (m, 2))."""
    a = poly_xy[:-1]  # (s, 2)
    ab = poly_xy[1:] - a
    ab2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
    p = points_xy[..., None, :] - a  # (..., s, 2)
    t = np.clip(np.einsum("...sj,sj->...s", p, ab) / ab2, 0.0, 1.0)
    d = p - t[..., None] * ab
    return np.sqrt(np.einsum("...sj,...sj->...s", d, d).min(axis=-1))


def along_track_m(point_xy: NDArray[np.float64], poly_xy: NDArray[np.float64]) -> float:
    """Distance along the polyline to the point's projection on its nearest segment."""
    a = poly_xy[:-1]
    ab = poly_xy[1:] - a
    ab2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
    t = np.clip(np.einsum("sj,sj->s", point_xy - a, ab) / ab2, 0.0, 1.0)
    d = point_xy - (a + t[:, None] * ab)
    k = int(np.argmin(np.einsum("sj,sj->s", d, d)))
    seg = np.sqrt(ab2)
    return float(seg[:k].sum() + t[k] * seg[k])


def first_ahead(points_xy: Sequence[Sequence[float]], start: int, pos_xy: Sequence[float]) -> int:
    """The first point from ``start`` on that ``pos_xy`` has not yet come abeam of, along the legs
    that lead to it: where to rejoin a route after a manoeuvre without turning back. The last point
    when all are behind. ``start`` >= 1 (point ``start - 1`` begins the leg). Plain arithmetic over
    points (an (m, 2) array or a list of pairs): it runs every step of a simulated manoeuvre."""
    x, y = float(pos_xy[0]), float(pos_xy[1])
    k = max(1, start)
    last = len(points_xy) - 1
    while k < last:
        (ax, ay), (bx, by) = points_xy[k - 1], points_xy[k]
        if (x - bx) * (bx - ax) + (y - by) * (by - ay) < 0.0:
            return k
        k += 1
    return min(k, last)
