"""The detection sensor: turns intruder truth into track updates (what the CAS gets).

Per sweep (``rate_hz``): every intruder within ``range_m`` of the ownship, minus dropouts (each
update lost with probability ``dropout_p``), with Gaussian position and velocity noise, reported
``latency_s`` late (the update carries the time it was observed, not the time it arrives). All
randomness comes from the injected, seeded generator. Defaults (docs/sitl.md): 6 km, 10 Hz, no
noise, no latency, no dropouts.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import NDArray

from sim_vehicles.intruders import IntruderSet
from uamcas_mav.core.inputs import TrackBatch
from uamcas_mav.geo.frame import course_of
from uamcas_mav.scenario import Sensor as SensorModel  # the scenario's [sensor] table is the model

_EMPTY = TrackBatch.empty()


class DetectionSensor:
    def __init__(self, model: SensorModel, rng: np.random.Generator) -> None:
        self.model = model
        self.rng = rng
        self._pending: deque[tuple[float, TrackBatch]] = deque()
        self.dropped = 0

    @property
    def idle(self) -> bool:
        """Nothing observed and not yet delivered (a latency queue empty)."""
        return not self._pending

    def sweep(self, t_s: float, intruders: IntruderSet, own_pos: NDArray[np.float64]) -> TrackBatch:
        """Observe now; return what arrives now (observations at least ``latency_s`` old)."""
        m = self.model
        if intruders.track_id.shape[0] == 0 and not self._pending:
            return _EMPTY
        active = intruders.active(t_s)
        if not active.any() and not self._pending:
            return _EMPTY  # nothing in the sky yet: no draws, no batch
        seen = active & (np.linalg.norm(intruders.pos - own_pos, axis=1) <= m.range_m)
        idx = np.flatnonzero(seen)
        if idx.size == 0 and not self._pending:
            return _EMPTY
        if m.dropout_p > 0 and idx.size:
            keep = self.rng.random(idx.size) >= m.dropout_p
            self.dropped += int((~keep).sum())
            idx = idx[keep]
        # no draws for a noise-free sensor (the default): nothing to add, and the generator's stream is
        # left to what does use it (dropouts, bird reactions)
        pos = intruders.pos[idx]
        vel = intruders.vel[idx]
        if m.position_sigma_m > 0:
            pos = pos + self.rng.normal(0.0, m.position_sigma_m, (idx.size, 3))
        if m.velocity_sigma_m_s > 0:
            vel = vel + self.rng.normal(0.0, m.velocity_sigma_m_s, (idx.size, 3))
        batch = TrackBatch.of(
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
        if m.latency_s <= 0:
            return batch
        self._pending.append((t_s, batch))
        out = []
        while self._pending and self._pending[0][0] <= t_s - m.latency_s + 1e-9:
            out.append(self._pending.popleft()[1])
        return TrackBatch.concat(*out) if out else TrackBatch.empty()
