"""What the engine is given: own state and a batch of sensor track updates, SI, mission frame.

Positions are metres in the mission frame (x east, y north, z up above the take-off vertiport,
see ``uamcas_mav.geo.frame``); courses are radians clockwise from north. Adapters convert from
MAVLink units and geodetic coordinates before calling the engine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uamcas_mav.errors import EngineInputError


class OwnState(NamedTuple):
    """The ownship's state at ``t_s``. A NamedTuple, not a frozen dataclass: one is built every step,
    and a frozen dataclass's ``__init__`` costs a microsecond of ``object.__setattr__`` more."""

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
        # One sum, not eight checks (it runs every step): a NaN or an infinity anywhere makes it non-finite;
        # so would a sum past 1e308, which no position, velocity or time of a flight comes near.
        return math.isfinite(
            self.t_s + self.x_m + self.y_m + self.z_m + self.ve_m_s + self.vn_m_s + self.vu_m_s + self.heading_rad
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


FIELDS = ("t_s", "x_m", "y_m", "z_m", "speed_m_s", "course_rad", "vz_m_s", "class_code")


@dataclass(frozen=True)
class TrackBatch:
    """Track updates as a struct of arrays, one column per update (the shape of ADSB_VEHICLE).

    ``fields`` is one read-only (8, n) float matrix with the rows of ``FIELDS``: ``t_s`` is the
    observation time of each update (its own timestamp, not the step time), ``class_code`` the
    intruder class code of Island 3 (small integers, exact as floats). One matrix, so that the
    engine validates a whole batch in one comparison, and read-only, so that it may keep views.
    Build it with ``of`` (or ``concat``), which refuses non-integral class codes: the wire carries
    them as integers, so a fraction is the adapter's bug, not sensor noise.
    """

    track_id: NDArray[np.int64]
    fields: NDArray[np.float64]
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
        ids = np.atleast_1d(np.array(track_id, np.int64))
        fields = np.empty((len(FIELDS), ids.shape[0]))
        for row, value in enumerate((t_s, x_m, y_m, z_m, speed_m_s, course_rad, vz_m_s, class_code)):
            fields[row] = value  # broadcasts scalars
        integral = isinstance(class_code, np.ndarray) and class_code.dtype.kind in "iu"  # whole by type
        if not integral and not np.array_equal(fields[7], np.round(fields[7]), equal_nan=True):
            raise EngineInputError(f"class codes must be whole numbers (Island 3 codes), got {fields[7]}")
        fields.flags.writeable = False
        ids.flags.writeable = False
        common = float(t_s) if np.ndim(t_s) == 0 else None  # type: ignore[arg-type]
        return cls(ids, fields, common)

    @classmethod
    def of_fields(
        cls, track_id: NDArray[np.int64], fields: NDArray[np.float64], common_t_s: float | None
    ) -> TrackBatch:
        """From a ready (8, n) matrix whose class-code row came from integers (a simulated sensor's):
        no check to make, nothing to copy. Both arrays are frozen here: the engine may keep views."""
        if fields.shape != (len(FIELDS), track_id.shape[0]):
            raise EngineInputError(f"fields must be ({len(FIELDS)}, {track_id.shape[0]}), got {fields.shape}")
        fields.flags.writeable = False
        track_id.flags.writeable = False
        return cls(track_id, fields, common_t_s)

    @classmethod
    def empty(cls) -> TrackBatch:
        """No reports: one frozen instance, shared, so that an idle step costs nothing to build."""
        return _EMPTY

    @classmethod
    def concat(cls, *batches: TrackBatch) -> TrackBatch:
        ids = np.concatenate([b.track_id for b in batches])
        fields = np.concatenate([b.fields for b in batches], axis=1)
        fields.flags.writeable = False
        return cls(ids, fields, None)

    def __len__(self) -> int:
        return int(self.track_id.shape[0])

    @property
    def t_s(self) -> NDArray[np.float64]:
        return self.fields[0]

    @property
    def x_m(self) -> NDArray[np.float64]:
        return self.fields[1]

    @property
    def y_m(self) -> NDArray[np.float64]:
        return self.fields[2]

    @property
    def z_m(self) -> NDArray[np.float64]:
        return self.fields[3]

    @property
    def speed_m_s(self) -> NDArray[np.float64]:
        return self.fields[4]

    @property
    def course_rad(self) -> NDArray[np.float64]:
        return self.fields[5]

    @property
    def vz_m_s(self) -> NDArray[np.float64]:
        return self.fields[6]

    @property
    def class_code(self) -> NDArray[np.float64]:
        return self.fields[7]


_EMPTY = TrackBatch.of(np.zeros(0, np.int64), [], [], [], [], [], [], [], [])
