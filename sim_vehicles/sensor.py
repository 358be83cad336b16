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
        self._rows: NDArray[np.float64] | None = None  # speed, course, climb, class of the last sweep
        self._rows_key: tuple[int, bytes] | None = None

    def _fields(self, t_s: float, idx: NDArray[np.int64], intruders: IntruderSet, pos: NDArray[np.float64],
                vel: NDArray[np.float64]) -> NDArray[np.float64]:  # fmt: skip
        """The batch's (8, n) matrix. Speed, course, climb and class change only when an intruder's
        velocity does (its ``vel_version``): while the same intruders are seen, those rows are reused."""
        f = np.empty((8, idx.size))
        f[0] = t_s
        f[1:4] = pos.T
        key = (intruders.vel_version, idx.tobytes())
        if self._rows_key == key and self._rows is not None and self.model.velocity_sigma_m_s == 0:
            f[4:] = self._rows
        else:
            f[4] = np.hypot(vel[:, 0], vel[:, 1])
            f[5] = course_of(vel[:, 0], vel[:, 1])
            f[6] = vel[:, 2]
            f[7] = intruders.class_code[idx]
            self._rows, self._rows_key = f[4:].copy(), key
        return f

    @property
    def idle(self) -> bool:
        """Nothing observed and not yet delivered (a latency queue empty)."""
        return not self._pending

    def sweep(self, t_s: float, intruders: IntruderSet, own_pos: NDArray[np.float64]) -> TrackBatch:
        """Observe now; return what arrives now (observations at least ``latency_s`` old)."""
        m = self.model
        if intruders.track_id.shape[0] == 0 and not self._pending:
            return _EMPTY
        rel = intruders.pos - own_pos
        seen = np.einsum("ij,ij->i", rel, rel) <= m.range_m * m.range_m
        if t_s < intruders.all_in_s:  # not every intruder in the sky yet
            active = intruders.active(t_s)
            if not active.any() and not self._pending:
                return _EMPTY  # nothing in the sky yet: no draws, no batch
            seen &= active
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
        batch = TrackBatch.of_fields(intruders.track_id[idx], self._fields(t_s, idx, intruders, pos, vel), t_s)
        if m.latency_s <= 0:
            return batch
        self._pending.append((t_s, batch))
        out = []
        while self._pending and self._pending[0][0] <= t_s - m.latency_s + 1e-9:
            out.append(self._pending.popleft()[1])
        return TrackBatch.concat(*out) if out else TrackBatch.empty()
