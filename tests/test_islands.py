"""Island data: the shipped files load; a bad file fails with one message naming file, key, reason."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

from uamcas_mav.errors import ConfigError
from uamcas_mav.islands import DATA_DIR, load_islands
from uamcas_mav.islands.configurations import CONFIGURATION_NAMES


def test_shipped_islands_match_the_spec(islands) -> None:
    c = islands.configurations
    assert tuple(c.by_name) == CONFIGURATION_NAMES
    assert c["vectored_thrust"].cruise_m_s == 78.0 and c["vectored_thrust"].climb_m_s == 1.7
    assert c["multicopter"].envelope.caution_m == 1670.0
    assert c.vertical_envelope == c["multicopter"].envelope
    for cfg in c.by_name.values():
        e = cfg.envelope
        assert e.caution_m > e.warning_m > e.collision_m == 152.0
    assert islands.manoeuvres.airborne.hover_timeout_s is None  # SPEC: none by default
    assert islands.manoeuvres.airborne.descend_alt_m == pytest.approx(800 * 0.3048)
    assert islands.geography.cruise_altitude_m == pytest.approx(1000 * 0.3048)


def test_islands_are_frozen(islands) -> None:
    with pytest.raises(AttributeError):
        islands.configurations["multicopter"].cruise_m_s = 1.0  # type: ignore[misc]


def edited(tmp_path: Path, file: str, old: str, new: str) -> Path:
    folder = tmp_path / "islands"
    shutil.copytree(DATA_DIR, folder)
    path = folder / file
    text = path.read_text()
    assert old in text, f"{old!r} not in {file}"
    path.write_text(text.replace(old, new, 1))
    return folder


BAD = [
    (
        "configurations.toml",
        "cruise_m_s = 30.6",
        'cruise_m_s = 30.6\ncolour = "red"',
        "configurations.multicopter.colour",
        "unknown key",
    ),
    ("configurations.toml", "climb_m_s = 2.5\n", "", "configurations.multicopter.climb_m_s", "missing required field"),
    (
        "configurations.toml",
        "cruise_m_s = 30.6",
        "cruise_kt = 59.5",
        "configurations.multicopter.cruise_kt",
        "wrong unit: expected 'cruise_m_s'",
    ),
    (
        "configurations.toml",
        "cruise_m_s = 30.6",
        "cruise_m_s = -3.0",
        "configurations.multicopter.cruise_m_s",
        "out of range",
    ),
    (
        "configurations.toml",
        "warning_m = 830.0",
        "warning_m = 1700.0",
        "configurations.multicopter.envelope.caution_m",
        "radii not nested",
    ),
    (
        "configurations.toml",
        "cruise_m_s = 30.6",
        'cruise_m_s = "fast"',
        "configurations.multicopter.cruise_m_s",
        "expected a number",
    ),
    (
        "configurations.toml",
        'shape = "concentric"',
        'shape = "triangular"',
        "configurations.multicopter.envelope.shape",
        "unknown value",
    ),
    ("geography.toml", 'via = ["V1", "V3", "V2"]', 'via = ["V1", "V9", "V2"]', "routes.route2.via", "unknown point"),
    (
        "geography.toml",
        "position = [48.35398, 11.78156]",
        "position = [148.35398, 11.78156]",
        "vertiports.V1.position",
        "out of range",
    ),
    ("intruders.toml", "detect_window_s = 3.0", "detect_window_s = nan", "tracking.detect_window_s", "finite"),
    (
        "manoeuvres.toml",
        'hover_timeout_s = "none"',
        'hover_timeout_s = "never"',
        "airborne.hover_timeout_s",
        "expected a number",
    ),
    ("manoeuvres.toml", "[ground]", "[ground\n", "-", "not valid TOML"),
]


@pytest.mark.parametrize(("file", "old", "new", "key", "reason"), BAD, ids=[b[3] + ":" + b[4] for b in BAD])
def test_bad_island_file_names_file_key_and_reason(tmp_path, file, old, new, key, reason) -> None:
    folder = edited(tmp_path, file, old, new)
    with pytest.raises(ConfigError) as info:
        load_islands(folder)
    err = info.value
    assert err.file == str(folder / file)
    assert err.key == key
    assert reason in err.reason
    assert str(err).startswith(f"{folder / file}: {key}: ")
    assert re.search(re.escape(reason), str(err))


def test_hover_timeout_can_be_set(tmp_path) -> None:
    folder = edited(tmp_path, "manoeuvres.toml", 'hover_timeout_s = "none"', "hover_timeout_s = 60.0")
    assert load_islands(folder).manoeuvres.airborne.hover_timeout_s == 60.0


def test_missing_file(tmp_path) -> None:
    with pytest.raises(ConfigError, match="file not found"):
        load_islands(tmp_path)
