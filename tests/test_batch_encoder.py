"""The batch encoder (``uamcas_mav.mavlink.batch``) against pymavlink: the same bytes, every field
of every report round-trips through pymavlink's decoder, and datagrams carry whole frames."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_vehicles.emitter import ADSB_BATCH, FEW_TO_PACK, FLAGS, adsb_frames, adsb_payloads, adsb_rows, callsign
from uamcas_mav.core.inputs import TrackBatch
from uamcas_mav.mavlink.batch import datagrams
from uamcas_mav.mavlink.codec import Codec

track = st.tuples(
    st.integers(0, 2**31 - 1),  # id
    st.floats(-30_000, 30_000), st.floats(-30_000, 30_000), st.floats(-500, 3_000),  # x, y, z
    st.floats(0, 700), st.floats(0, 2 * math.pi, exclude_max=True), st.floats(-400, 400),  # speed, course, vz
    st.sampled_from([0, 1, 2, 7]),  # class code (7: one the prefix table does not know)
)  # fmt: skip


def expected(batch: TrackBatch, frame, k: int) -> dict:
    """One report's fields by the scalar formula of the per-message emitter (Python's round, clipping)."""
    lat, lon, alt = frame.to_geodetic(batch.x_m[k : k + 1], batch.y_m[k : k + 1], batch.z_m[k : k + 1])
    code, tid = int(batch.class_code[k]), int(batch.track_id[k])
    return {
        "ICAO_address": tid & 0xFFFFFF,
        "lat": round(float(lat[0]) * 1e7),
        "lon": round(float(lon[0]) * 1e7),
        "altitude_type": mavlink.ADSB_ALTITUDE_TYPE_GEOMETRIC,
        "altitude": round(float(alt[0]) * 1000),
        "heading": round(math.degrees(float(batch.course_rad[k])) * 100) % 36000,
        "hor_velocity": min(round(float(batch.speed_m_s[k]) * 100), 65535),
        "ver_velocity": max(-32768, min(32767, round(float(batch.vz_m_s[k]) * 100))),
        "callsign": callsign(code, tid),
        "emitter_type": mavlink.ADSB_EMITTER_TYPE_UAV if code == 1 else mavlink.ADSB_EMITTER_TYPE_NO_INFO,
        "tslc": 0,
        "flags": FLAGS,
        "squawk": 0,
    }


@settings(max_examples=60, deadline=None)
@given(st.lists(track, min_size=1, max_size=40, unique_by=lambda r: r[0]), st.integers(0, 255))
def test_batch_frames_are_pymavlinks_frames_and_decode_to_every_field(islands, rows, seq) -> None:
    cols = list(zip(*rows, strict=True))
    batch = TrackBatch.of(np.array(cols[0]), 5.0, *cols[1:7], np.array(cols[7]))
    frame = islands.geography.frame
    batched, single = Codec(1, 156), Codec(1, 156)
    batched.mav.seq = single.mav.seq = seq
    blob, ends = adsb_frames(batch, frame, batched.mav)
    want = [expected(batch, frame, k) for k in range(len(batch))]
    reference = b"".join(
        single.encode(single.mav.adsb_vehicle_encode(**{**w, "callsign": w["callsign"].encode()})) for w in want
    )
    assert blob == reference  # byte for byte: payload, stripped zeros, sequence numbers, CRC
    assert batched.mav.seq == single.mav.seq == (seq + len(batch)) % 256
    assert ends[-1] == len(blob)
    decoded = Codec(255, 0).decode(blob)
    assert len(decoded) == len(batch)
    for m, w in zip(decoded, want, strict=True):
        assert m.get_type() == "ADSB_VEHICLE" and m.get_srcComponent() == 156
        assert {f: getattr(m, f) for f in w} == w


@pytest.mark.parametrize("n", [100, 1200])  # numpy builds the frames from 64, the CRC runs column-wise from 768
def test_many_frames_take_the_array_paths_and_still_match(islands, n) -> None:
    rng = np.random.default_rng(3)
    batch = TrackBatch.of(np.arange(n), 1.0, rng.uniform(-9e3, 9e3, n), rng.uniform(-9e3, 9e3, n),
                          rng.uniform(0, 900, n), rng.uniform(0, 60, n), rng.uniform(0, 6.28, n),
                          rng.uniform(-10, 10, n), rng.integers(0, 3, n))  # fmt: skip
    frame, single = islands.geography.frame, Codec(1, 156)
    blob, _ = adsb_frames(batch, frame, Codec(1, 156).mav)
    want = [expected(batch, frame, k) for k in range(n)]
    assert blob == b"".join(
        single.encode(single.mav.adsb_vehicle_encode(**{**w, "callsign": w["callsign"].encode()})) for w in want
    )
    decoded = Codec(255, 0).decode(blob)
    assert [m.ICAO_address for m in decoded] == list(range(n))
    assert [m.callsign for m in decoded[:3]] == [callsign(int(c), i) for i, c in enumerate(batch.class_code[:3])]


@settings(max_examples=80, deadline=None)
@given(st.lists(track, min_size=1, max_size=FEW_TO_PACK + 4, unique_by=lambda r: r[0]))
def test_a_few_reports_packed_one_by_one_are_the_array_payloads_bit_for_bit(islands, rows) -> None:
    """The report-by-report path (one or two points converted singly, more as one array) against the
    numpy one, on both sides of where ``adsb_frames`` switches between them."""
    cols = list(zip(*rows, strict=True))
    batch = TrackBatch.of(np.array(cols[0]), 5.0, *cols[1:7], np.array(cols[7]))
    frame = islands.geography.frame
    want = adsb_payloads(batch, frame).tobytes()
    assert adsb_rows(batch, frame) == want
    tails: dict = {}
    assert adsb_rows(batch, frame, tails) == want  # the tails packed and kept
    assert len(tails) == len(batch)
    assert adsb_rows(batch, frame, tails) == want  # the tails taken from what was kept
    moved = TrackBatch.of(batch.track_id, 6.0, batch.x_m + 17.5, batch.y_m - 3.25, batch.z_m + 1.0, batch.speed_m_s,
                          batch.course_rad, batch.vz_m_s, batch.class_code)  # fmt: skip
    assert adsb_rows(moved, frame, tails) == adsb_payloads(moved, frame).tobytes()  # new positions, kept tails
    turned = TrackBatch.of(batch.track_id, 6.0, batch.x_m, batch.y_m, batch.z_m, batch.speed_m_s + 1.0,
                           (batch.course_rad + 0.5) % (2 * math.pi), -batch.vz_m_s, batch.class_code)  # fmt: skip
    assert adsb_rows(turned, frame, tails) == adsb_payloads(turned, frame).tobytes()  # a new velocity: new tails


def test_a_value_that_does_not_fit_leaves_the_few_path_to_the_array_one(islands) -> None:
    frame = islands.geography.frame
    for row, bad in ((4, math.nan), (4, -3.0), (3, 1e300)):  # NaN, a negative speed, an altitude past its field
        values = [[10.0, 20.0], [0.0, 5.0], [300.0, 300.0], [12.0, 13.0], [0.5, 1.0], [0.0, 0.0]]
        values[row - 1][1] = bad
        batch = TrackBatch.of(np.array([1, 2]), 5.0, *values, np.array([1, 2]))
        assert adsb_rows(batch, frame) is None
        with np.errstate(invalid="ignore", over="ignore"):
            expected_blob, _ = ADSB_BATCH.encode(adsb_payloads(batch, frame), Codec(1, 156).mav)
            blob, _ = adsb_frames(batch, frame, Codec(1, 156).mav)
        assert blob == expected_blob


@given(st.lists(st.integers(12, 300), min_size=1, max_size=200), st.integers(280, 2000))
def test_datagrams_carry_whole_frames_within_the_size(sizes, max_bytes) -> None:
    ends = np.cumsum(sizes)
    blob = bytes(int(ends[-1]))
    out = list(datagrams(blob, ends, max_bytes))
    assert b"".join(out) == blob
    cuts = set(np.cumsum([len(d) for d in out]).tolist())
    assert cuts <= set(ends.tolist())  # every datagram ends where a frame ends
    assert all(len(d) <= max_bytes or len(d) in sizes for d in out)  # only a frame too big travels alone
