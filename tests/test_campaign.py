"""The validation campaign: every shipped scenario loads, the vectored-thrust campaign in process
gives each SPEC row's decisions (manoeuvres, diversion destinations, the collision of row 14 and
none in 1-13), the five ground outcomes, and a re-run writes byte-identical files."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from uamcas_mav.campaign.plan import SCENARIO_ROOT, find_scenarios, plan_flights
from uamcas_mav.campaign.report import theoretical_s
from uamcas_mav.campaign.results import manoeuvre_sequence
from uamcas_mav.campaign.runner import fly_all
from uamcas_mav.cli import main as cli
from uamcas_mav.scenario import load_scenario

pytestmark = [pytest.mark.xdist_group("campaign"), pytest.mark.batch]  # one worker flies the campaign once

VT = "vectored_thrust"
FIRST = {  # SPEC's tactical action per row (vectored thrust: head-on drones turn right)
    1: "Hover", 2: "Hover", 3: "Continue", 4: "Continue", 5: "TurnTo", 6: "TurnTo", 7: "ParallelOffset",
    8: "ParallelOffset", 9: "DescendAndHover", 10: "DescendAndHover", 11: "TurnTo", 12: "TurnTo", 13: "TurnTo",
    14: "DescendAndHover",
}  # fmt: skip
EMERGENCY = {  # SPEC's emergency action per unpredictable row, and where the diversion lands
    2: ("TurnTo", "left", "V3"), 4: ("TurnTo", "right", "V3"), 6: ("TurnTo", "right", "V3"),
    8: ("ParallelOffset", None, "V3"), 10: ("TurnTo", "right", "V3"), 11: ("TurnTo", "right", "V2"),
    12: ("TurnTo", "right", "V2"), 13: ("TurnTo", "right", "V3"), 14: ("TurnTo", "right", "V3"),
}  # fmt: skip
GROUND = {"01": 0.0, "02": 300.0, "03": 360.0, "04": 660.0, "05": None}


@pytest.fixture(scope="module")
def vt() -> dict[tuple[str, bool], dict]:
    flights = plan_flights(find_scenarios(), [VT])
    rows = fly_all(flights, jobs=1, progress=False)
    return {(r["scenario"], r["cas"]): r for r in rows}


def _row(results: dict, n: int, cas: bool = True) -> dict:
    return next(r for (name, on), r in results.items() if on == cas and name.startswith(f"{n:02d}_"))


def test_every_shipped_scenario_loads(islands) -> None:
    files = find_scenarios()
    kinds = [load_scenario(f, islands).kind for f in files]
    assert kinds.count("airborne") == 14 and kinds.count("ground") == 5 and kinds.count("reference") == 2
    rows = sorted(load_scenario(f, islands).spec_row for f in files if "airborne" in f.parts)
    assert rows == list(range(1, 15))


@pytest.mark.parametrize("n", range(1, 15))
def test_each_row_flies_its_decisions(vt, n) -> None:
    r = _row(vt, n)
    seq = [m for m in manoeuvre_sequence(r["events"]) if m != "DepartOnRoute"]
    assert seq[0] == FIRST[n], seq
    emergency = [e for e in r["events"] if e["phase"] == "emergency" and e["action"].split(" ")[0] in FIRST.values()]
    if n in EMERGENCY:
        kind, side, dest = EMERGENCY[n]
        assert emergency and emergency[0]["action"].startswith(kind), seq
        if side:
            assert f"({side})" in emergency[0]["action"]
        assert f"DivertTo {dest}" in [e["action"] for e in r["events"]] and r["destination"] == dest
    elif n == 9:  # documented (docs/scenarios.md): at 78 m/s it cannot stop short of the bird
        assert emergency and r["destination"] == "V3"
    else:
        assert not emergency and r["destination"] == "V2" and seq[-1] == "ResumeRoute", seq
    assert r["collision"] is (n == 14)  # the erratic bird hits; nothing else does


def test_without_cas_the_encounters_hit_and_cas_raises_cpa(vt) -> None:
    for n in range(1, 15):
        on, off = _row(vt, n), _row(vt, n, cas=False)
        assert off["events"] == [] or all(e["phase"] != "tactical" for e in off["events"])
        if n in (1, 3):  # the crossing drones miss by design (0.9 / 0.75 caution radii)
            assert not off["collision"]
            continue
        assert off["collision"], n
        if n != 14:
            assert on["cpa_m"] > 10 * off["cpa_m"] + 100.0, (n, on["cpa_m"], off["cpa_m"])


def test_the_five_ground_outcomes(vt) -> None:
    for prefix, delay in GROUND.items():
        r = next(r for (name, on), r in vt.items() if on and name.startswith(f"ground_{prefix}"))
        assert r["ground_delay_s"] == delay, r["scenario"]
        if delay is None:
            assert r["route"] is None and r["flight_time_s"] is None
        else:
            assert r["route"] == ("route2" if delay >= 360 else "route1") and r["destination"] == "V2"


def test_reference_flights_match_the_theoretical_times(vt, islands) -> None:
    for route in ("route1", "route2"):
        r = vt[(f"reference_{route}", True)]
        t = theoretical_s(islands, route, VT)["total_s"]
        assert r["air_delay_s"] == pytest.approx(0.0, abs=0.5)
        assert t < r["flight_time_s"] < t + 60.0  # acceleration, braking and turns on top of d / v


def test_campaign_files_repeat_byte_for_byte(tmp_path) -> None:
    args = ["campaign", "--configs", VT, "multicopter", "--scenarios", "airborne/0[15]_*", "--jobs", "2",
            "--no-progress"]  # fmt: skip
    assert cli([*args, "--out", str(tmp_path / "a")]) == 0
    assert cli([*args, "--out", str(tmp_path / "b")]) == 0
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert {"results.csv", "results.json", "report.md", "fig08_cpa_with_without_cas.png"} <= set(names)
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    csv = (tmp_path / "a/results.csv").read_text().splitlines()
    assert len(csv) == 1 + 2 * 2 * 2  # header + 2 scenarios x 2 configurations x CAS on/off
    report = (tmp_path / "a/report.md").read_text()
    assert "## Table 1" in report and "## The paper's five findings, checked" in report
    assert re.search(r"\| 5 \| vectored_thrust \| 0 \| [0-9.]+ \|", report)


def test_unknown_scenario_glob_is_a_clear_error(capsys) -> None:
    assert cli(["campaign", "--scenarios", "nothing-like-this*", "--no-progress"]) == 2
    assert "no scenario under" in capsys.readouterr().err


def test_scenario_root_is_the_shipped_folder() -> None:
    assert (SCENARIO_ROOT / "airborne").is_dir() and Path(SCENARIO_ROOT).name == "scenarios"


def test_energy_proxy_follows_momentum_theory_and_hovering_costs(vt, islands) -> None:
    p = islands.configurations[VT].power
    w = p.mass_kg * 9.80665
    ideal_kw = w**1.5 / (2 * 1.225 * p.disk_area_m2) ** 0.5 / 1e3
    assert p.hover_kw() == pytest.approx(ideal_kw / p.figure_of_merit, rel=1e-3)
    assert p.hover_kw() > 5 * p.cruise_kw(78.0)  # small ducted fans: a hover costs megawatts
    ref = vt[("reference_route1", True)]["energy_kwh"]
    for n in (1, 5, 7):  # flights that land at V2 after a detour or a hover cost more than the reference
        r = _row(vt, n)
        assert r["destination"] == "V2" and r["energy_kwh"] > ref, (n, r["energy_kwh"], ref)
