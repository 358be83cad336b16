"""The intersecting-circle envelope of forward flight (an island option): each level is the union of a
circle on the ownship and one ``forward_shift`` radii ahead; the engine classifies with it only in
forward flight."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from uamcas_mav.errors import ConfigError
from uamcas_mav.islands import DATA_DIR, load_islands
from uamcas_mav.islands.configurations import CAUTION, NONE, WARNING


def test_the_forward_circle_reaches_ahead_not_abeam_or_behind(islands) -> None:
    env = islands.configurations["vectored_thrust"].envelope
    fwd = dataclasses.replace(env, shape="intersecting", forward_shift=0.5)
    r = env.caution_m
    # ahead 1.4 R, abeam 1.05 R, behind 1.05 R, ahead 0.9 W (inside warning either way)
    h = np.array([1.4 * r, 1.05 * r, 1.05 * r, 0.9 * env.warning_m])
    ahead = np.array([1.4 * r, 0.0, -1.05 * r, 0.9 * env.warning_m])
    v = np.zeros(4)
    assert list(env.levels(h, v, ahead)) == [NONE, NONE, NONE, WARNING]  # concentric ignores "ahead"
    assert list(fwd.levels(h, v, ahead)) == [CAUTION, NONE, NONE, WARNING]
    assert list(fwd.levels(h, v)) == list(env.levels(h, v))  # without a ground track: the circles
    assert fwd.caution_reach_m == pytest.approx(1.5 * r)


def test_an_intersecting_envelope_in_the_island_file(tmp_path) -> None:
    for f in DATA_DIR.glob("*.toml"):
        (tmp_path / f.name).write_text(f.read_text())
    cfg = tmp_path / "configurations.toml"
    text = cfg.read_text()
    cfg.write_text(text.replace('shape = "concentric"', 'shape = "intersecting"\nforward_shift = 0.5', 1))
    env = load_islands(tmp_path).configurations["multicopter"].envelope
    assert env.shape == "intersecting" and env.forward_shift == 0.5
    cfg.write_text(text.replace('shape = "concentric"', 'shape = "intersecting"\nforward_shift = 1.5', 1))
    with pytest.raises(ConfigError) as info:
        load_islands(tmp_path)
    assert info.value.key.endswith("forward_shift")
