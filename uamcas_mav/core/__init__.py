"""The UAM-CAS decision core: pure, deterministic, no I/O and no clock (time is passed in).

``AirborneEngine.step(now_s, own, tracks)`` and ``DepartureCheck.step(now_s, tracks)`` take
values and return values; the MAVLink daemon, the simulator and the batch tools drive them.
"""

from uamcas_mav.core.airborne import AirborneEngine, StepResult
from uamcas_mav.core.ground import DepartureCheck, GroundDecision
from uamcas_mav.core.inputs import OwnState, TrackBatch
from uamcas_mav.core.phases import Phase

__all__ = ["AirborneEngine", "DepartureCheck", "GroundDecision", "OwnState", "Phase", "StepResult", "TrackBatch"]
