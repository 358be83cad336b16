"""A flight's CPA from its truth (``uamcas_mav.runner.metrics.truth_cpa``), all intervals at once, against the
reference: one interval at a time, as ``metrics`` took it before (the same closest approach to the last
bit, the same first interval and intruder to reach it, the same envelope verdicts)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from uamcas_mav.geo.cpa import cpa
from uamcas_mav.islands.configurations import Envelope
from uamcas_mav.runner.metrics import truth_cpa

ENV = Envelope("concentric", caution_m=2000.0, warning_m=500.0, collision_m=50.0, caution_half_height_m=300.0,
               warning_half_height_m=150.0, collision_half_height_m=30.0)  # fmt: skip


def one_interval_at_a_time(t, own, intr, env):
    best = (math.inf, math.inf, math.inf, math.nan)
    collision = warning = False
    if intr.ndim != 3 or not intr.shape[1]:
        return best, collision, warning
    for k in range(len(t) - 1):
        dt = t[k + 1] - t[k]
        if dt <= 0:
            continue
        rel = intr[k] - own[k]
        relv = (intr[k + 1] - own[k + 1] - rel) / dt
        if not np.isfinite(rel).all() or not np.isfinite(relv).all():
            ok = np.isfinite(rel).all(axis=1) & np.isfinite(relv).all(axis=1)
            if not ok.any():
                continue
            rel, relv = np.where(ok[:, None], rel, 1e12), np.where(ok[:, None], relv, 0.0)
        c = cpa(rel, relv, dt)
        i = int(np.argmin(c.distance_m))
        if c.distance_m[i] < best[0]:
            best = (float(c.distance_m[i]), float(c.horizontal_m[i]), float(c.vertical_m[i]), float(t[k] + c.t_s[i]))
        collision |= bool(((c.horizontal_m <= env.collision_m) & (c.vertical_m <= env.collision_half_height_m)).any())
        warning |= bool(((c.horizontal_m <= env.warning_m) & (c.vertical_m <= env.warning_half_height_m)).any())
    return best, collision, warning


@st.composite
def truths(draw):
    samples, n = draw(st.integers(2, 40)), draw(st.integers(0, 5))
    steps = draw(arrays(float, samples - 1, elements=st.sampled_from([0.0, 0.05, 0.1, 1.0])))
    t = np.concatenate([[0.0], np.cumsum(steps)])  # repeated times too (a touch-down's sample)
    pos = st.floats(-3_000, 3_000, allow_nan=False) | st.sampled_from([0.0, 10.0, 20.0])  # near and far
    own = draw(arrays(float, (samples, 3), elements=pos))
    intr = draw(arrays(float, (samples, n, 3), elements=pos | st.just(math.nan)))  # NaN: not in the sky yet
    return t, own, intr


@settings(max_examples=300, deadline=None)
@given(truths(), st.integers(1, 7))
def test_all_intervals_at_once_is_one_at_a_time(truth, chunk) -> None:
    t, own, intr = truth
    best, collision, warning = truth_cpa(t, own, intr, ENV, chunk)  # intervals split across chunks too
    ref_best, ref_collision, ref_warning = one_interval_at_a_time(t, own, intr, ENV)
    assert (collision, warning) == (ref_collision, ref_warning)
    assert best == ref_best or (math.isinf(best[0]) and math.isinf(ref_best[0]))


def test_an_intruder_in_the_envelope_is_found() -> None:
    """An anchor for the property: a head-on pair that meets, and an intruder that never appears."""
    t = np.arange(0.0, 10.0, 1.0)
    own = np.zeros((10, 3))
    intr = np.full((10, 2, 3), math.nan)
    intr[:, 0] = 0.0
    intr[:, 0, 0] = 45.0 - 10.0 * t  # passes through the ownship between t = 4 and 5
    (d, h, v, at), collision, warning = truth_cpa(t, own, intr, ENV)
    assert collision and warning and d == h == v == 0.0 and at == 4.5
