"""The vectored-thrust campaign over MAVLink (SITL and daemon as separate processes, lockstep) agrees
with the in-process campaign, scenario by scenario: the same manoeuvre sequence up to the
encounter's resolution (the first ResumeRoute or DivertTo: what comes after is a later encounter
whose timing the two fly differently, e.g. row 7's drone seen again from the left over MAVLink),
the same landing and collision verdict, and CPA within 5 % + 10 m (the SITL steps at 0.05 s and
flies an ArduPilot-like autopilot through guided targets; the in-process kinematics step at 0.1 s)."""

from __future__ import annotations

import pytest

from uamcas_mav.campaign.plan import Flight, find_scenarios
from uamcas_mav.campaign.results import manoeuvre_sequence
from uamcas_mav.campaign.runner import fly

pytestmark = pytest.mark.batch

AIRBORNE = find_scenarios(pattern="airborne/*")


def executed(row: dict) -> list[str]:
    """Manoeuvres as flown: in process every one is; over MAVLink the ones the autopilot accepted
    (and Continue, which sends nothing)."""
    if row["mode"] == "inprocess":
        events = row["events"]
    else:
        events = [e for e in row["events"] if e.get("status") == "executed" or e["action"] == "continue"]
    seq = [m for m in manoeuvre_sequence(events) if m != "DepartOnRoute"]
    end = next((i for i, m in enumerate(seq) if m in ("ResumeRoute", "DivertTo")), len(seq) - 1)
    return seq[: end + 1]


@pytest.mark.parametrize("scenario", AIRBORNE, ids=lambda p: p.stem[:2])
def test_mavlink_and_inprocess_agree(scenario) -> None:
    flight = Flight(str(scenario), "vectored_thrust", True)
    a, b = fly(flight, "inprocess"), fly(flight, "mavlink")
    assert b["mode"] == "mavlink"
    assert executed(a) == executed(b)
    assert (a["destination"], a["collision"], a["route"]) == (b["destination"], b["collision"], b["route"])
    assert abs(a["cpa_m"] - b["cpa_m"]) <= 0.05 * a["cpa_m"] + 10.0, (a["cpa_m"], b["cpa_m"])
