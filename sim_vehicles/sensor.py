"""The detection sensor: turns intruder truth into track updates (what the CAS gets).

Range-limited, at a fixed update rate, with optional Gaussian position and velocity noise
drawn from an injected, seeded generator. Latency and dropouts belong to the SITL's sensor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim_vehicles.intruders import IntruderSet
from uamcas_mav.core.inputs import TrackBatch
from uamcas_mav.geo.frame import course_of


@dataclass(frozen=True)
class SensorModel:
    range_m: float = 6000.0
    rate_hz: float = 10.0
    position_sigma_m: float = 0.0
    velocity_sigma_m_s: float = 0.0


def sense(
    model: SensorModel, t_s: float, intruders: IntruderSet, own_pos: NDArray[np.float64], rng: np.random.Generator
) -> TrackBatch:
    seen = intruders.active(t_s) & (np.linalg.norm(intruders.pos - own_pos, axis=1) <= model.range_m)
    idx = np.flatnonzero(seen)
    pos = intruders.pos[idx] + rng.normal(0.0, model.position_sigma_m, (idx.size, 3))
    vel = intruders.vel[idx] + rng.normal(0.0, model.velocity_sigma_m_s, (idx.size, 3))
    return TrackBatch.of(
        intruders.track_id[idx],
        t_s,
        pos[:, 0],
        pos[:, 1],
        pos[:, 2],
        np.hypot(vel[:, 0], vel[:, 1]),
        course_of(vel[:, 0], vel[:, 1]),
        vel[:, 2],
        intruders.class_code[idx],
    )
