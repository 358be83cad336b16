"""``uamcas run --plot`` and ``uamcas plot``: the PNG and the KML of a flight, checked for what they
say (the paths start at V1, the CPA placemark names the run's CPA), not only that they exist."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from tests.daemon_harness import SCENARIO_5

pytestmark = pytest.mark.batch

KML = "{http://www.opengis.net/kml/2.2}"


def uamcas(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uamcas_mav", *args], capture_output=True, text=True, timeout=300)


def test_run_plot_writes_a_png_and_a_kml_of_the_flight(tmp_path, islands) -> None:
    work = tmp_path / "run"
    r = uamcas("run", str(SCENARIO_5), "--config", "multicopter", "--workdir", str(work), "--plot", "--json",
               str(tmp_path / "r.json"))  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    result = json.loads((tmp_path / "r.json").read_text())
    assert (work / "flight.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    doc = ET.parse(work / "flight.kml").getroot()
    marks = {m.findtext(f"{KML}name"): m for m in doc.iter(f"{KML}Placemark")}
    own = marks["ownship"].findtext(f".//{KML}coordinates").split()
    lon, lat, alt = map(float, own[0].split(","))
    v1 = islands.geography.vertiports["V1"]
    assert abs(lat - v1.lat_deg) < 1e-5 and abs(lon - v1.lon_deg) < 1e-5 and abs(alt - v1.elevation_amsl_m) < 1.0
    assert "intruder 1" in marks and any(n.startswith("tactical at t=") for n in marks)
    cpa = next(n for n in marks if n.startswith("CPA ") and "ownship" in n)
    assert int(re.match(r"CPA (\d+) m", cpa).group(1)) == round(result["cpa_m"])  # the run's own CPA
    # the same from the folder, elsewhere
    r = uamcas("plot", str(work), "--out", str(tmp_path / "again"))
    assert r.returncode == 0 and (tmp_path / "again" / "flight.kml").read_text() == (work / "flight.kml").read_text()


def test_plot_of_a_folder_that_is_not_a_run_is_one_line(tmp_path) -> None:
    r = uamcas("plot", str(tmp_path))
    said = f"uamcas: error: {tmp_path}: no run.json (a folder from uamcas run --workdir)"
    assert r.returncode == 2 and r.stderr.strip() == said
