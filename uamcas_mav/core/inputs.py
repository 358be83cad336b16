"""What the engine is given: own state and a batch of sensor track updates, SI, mission frame.

Positions are metres in the mission frame (x east, y north, z up above the take-off vertiport,
see ``uamcas_mav.geo.frame``); courses are radians clockwise from north. Adapters convert from
MAVLink units and geodetic coordinates before calling the engine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class OwnState:
    t_s: float
    x_m: float
    y_m: float
    z_m: float
    ve_m_s: float
    vn_m_s: float
    vu_m_s: float
    heading_rad: float
    on_ground: bool = False
    #: Course the ownship will fly when it resumes its mission (to the active waypoint), from
    #: the adapter that knows the mission; None: its heading. Used to judge clear of conflict.
    resume_course_rad: float | None = None

    @property
    def valid(self) -> bool:
        """A position and velocity the engine can trust (finite numbers)."""
        return all(
            math.isfinite(v)
            for v in (self.t_s, self.x_m, self.y_m, self.z_m, self.ve_m_s, self.vn_m_s, self.vu_m_s, self.heading_rad)
        )

    @property
    def ground_speed_m_s(self) -> float:
        return math.hypot(self.ve_m_s, self.vn_m_s)

    @property
    def course_rad(self) -> float:
        """Course over ground; the heading when (almost) stationary, where course is undefined."""
        if self.ground_speed_m_s < 0.5:
            return self.heading_rad % (2 * math.pi)
        return math.atan2(self.ve_m_s, self.vn_m_s) % (2 * math.pi)

    def position(self) -> NDArray[np.float64]:
        return np.array([self.x_m, self.y_m, self.z_m])

    def velocity(self) -> NDArray[np.float64]:
        return np.array([self.ve_m_s, self.vn_m_s, self.vu_m_s])


@dataclass(frozen=True)
class TrackBatch:
    """Track updates as a struct of arrays, one row per update (the shape of ADSB_VEHICLE).

    ``t_s`` is the observation time of each update (its own timestamp, not the step time);
    ``class_code`` is the intruder class code of Island 3.
    """

    track_id: NDArray[np.int64]
    t_s: NDArray[np.float64]
    x_m: NDArray[np.float64]
    y_m: NDArray[np.float64]
    z_m: NDArray[np.float64]
    speed_m_s: NDArray[np.float64]
    course_rad: NDArray[np.float64]
    vz_m_s: NDArray[np.float64]
    class_code: NDArray[np.int64]
    #: Set when every update was observed at this one time (one sensor sweep): lets the engine
    #: skip extrapolating the table to "now" when it is that time.
    common_t_s: float | None = None

    @classmethod
    def of(
        cls,
        track_id: ArrayLike,
        t_s: ArrayLike,
        x_m: ArrayLike,
        y_m: ArrayLike,
        z_m: ArrayLike,
        speed_m_s: ArrayLike,
        course_rad: ArrayLike,
        vz_m_s: ArrayLike,
        class_code: ArrayLike,
    ) -> TrackBatch:
        ids = np.atleast_1d(np.asarray(track_id, np.int64))
        n = ids.shape[0]

        def f(a: ArrayLike, dtype: type = np.float64) -> NDArray:
            arr = np.asarray(a, dtype)
            return arr.copy() if arr.shape == (n,) else np.full(n, arr, dtype)

        common = float(t_s) if np.ndim(t_s) == 0 else None  # type: ignore[arg-type]
        return cls(ids, f(t_s), f(x_m), f(y_m), f(z_m), f(speed_m_s), f(course_rad), f(vz_m_s), f(class_code, np.int64),
                   common)

    @classmethod
    def empty(cls) -> TrackBatch:
        return cls.of(np.zeros(0, np.int64), [], [], [], [], [], [], [], np.zeros(0, np.int64))

    def __len__(self) -> int:
        return int(self.track_id.shape[0])
