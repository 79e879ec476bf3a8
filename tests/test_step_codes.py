"""RTTC (spec 4.5.1): rotation steps as 2-byte codes, how the encoder rounds to them, and the chunk."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import rtcodec
from rtcodec.errors import CorruptDataError, InvalidArgumentError
from rtcodec.format.chunks import (
    TransformTable,
    decode_rotation_step_codes,
    representable_rotation_steps,
    rotation_step_codes,
    steps_have_codes,
)
from rtcodec.format.constants import TAG_RTTB, TAG_RTTC, VERSION_MAJOR, VERSION_MINOR
from rtcodec.samples import sample_animation


@given(st.floats(1e-12, 1e6), st.lists(st.floats(-60.0, 60.0), min_size=1, max_size=20))
def test_codes_give_the_largest_step_not_above_the_asked_one(translation_step, log2_factors):
    steps = translation_step * np.exp2(np.array(log2_factors))
    codes = rotation_step_codes(steps, translation_step)
    assert codes is not None and codes.dtype == np.uint16
    decoded = decode_rotation_step_codes(codes, translation_step)
    assert np.all(decoded <= steps) and np.all(decoded > steps * (1 - 1 / 256))
    above = codes < 65535
    assert np.all(decode_rotation_step_codes(codes[above].astype(np.int64) + 1, translation_step) > steps[above])
    # a step on the grid is its own code: the encoder's steps survive the chunk unchanged
    assert np.array_equal(rotation_step_codes(decoded, translation_step), codes)
    assert steps_have_codes(representable_rotation_steps(steps, translation_step), translation_step)


def test_code_formula_by_hand():
    # code 0x7F00: e = 127, m = 0, factor ldexp(256, -9) = 0.5; 0x8001: e = 128, m = 1, factor 257 / 256
    np.testing.assert_array_equal(
        decode_rotation_step_codes(np.array([0x7F00, 0x8001, 0, 0xFFFF]), 2.0),
        [1.0, 2.0 * 257 / 256, 2.0 * 2.0**-128, 2.0 * 511 * 2.0**119],
    )


@pytest.mark.parametrize(
    "steps, translation_step",
    [
        ([2.0**-140], 1.0),  # factor below the smallest code
        ([2.0**130], 1.0),  # above the largest
        ([0.0], 1.0),
        ([math.inf], 1.0),
        ([math.nan], 1.0),
        ([-0.5], 1.0),
        ([0.5], 0.0),
        ([0.5], math.inf),
    ],
)
def test_steps_without_codes(steps, translation_step):
    assert rotation_step_codes(np.array(steps), translation_step) is None
    assert not steps_have_codes(np.array(steps), translation_step)
    np.testing.assert_array_equal(
        representable_rotation_steps(np.array(steps), translation_step), steps
    )  # left for RTTB


def _table(steps, compact: bool) -> TransformTable:
    rotation = np.array([[5, 0, 0], [7, 0, 0], [10, 0, 0]])
    return TransformTable(
        0.5,
        np.array(steps),
        np.array([[True, True]]),
        rotation,
        np.zeros((3, 3), dtype=np.int64),
        2,
        2,
        compact_steps=compact,
    )


def test_bytes_of_spec_4_5_1_example():
    """spec 4.5's example as RTTC: the step 0.25 = 0.5 x 0.5 is code 0x7F00, stored 00 7f."""
    rttc, rttb = _table([0.25], True), _table([0.25], False)
    assert rttc.tag == TAG_RTTC and rttb.tag == TAG_RTTB
    fixed = struct.pack("<IIdBHB", 1, 3, 0.5, 2, 2, 0)
    assert rttc.to_payload() == fixed + bytes([0x00, 0x7F]) + rttb.to_payload()[len(fixed) + 8 :]
    parsed = TransformTable.from_payload(rttc.to_payload(), 1, 3, TAG_RTTC)
    assert parsed.compact_steps and parsed.rotation_steps.tolist() == [0.25]
    np.testing.assert_array_equal(parsed.rotation_ints, rttc.rotation_ints)


def test_compact_steps_off_the_grid_are_refused():
    with pytest.raises(InvalidArgumentError, match="RTTC rotation steps"):
        _table([0.2500001], True).to_payload()


def test_a_code_that_overflows_is_corrupt_data():
    payload = bytearray(_table([0.25], True).to_payload())
    payload[8:16] = struct.pack("<d", 1e300)
    payload[20:22] = (0xFFFF).to_bytes(2, "little")  # 1e300 x 511 x 2**119 is not finite
    with pytest.raises(CorruptDataError, match="rotation step must be finite"):
        TransformTable.from_payload(bytes(payload), 1, 3, TAG_RTTC)
    with pytest.raises(CorruptDataError, match="RTTC too short"):
        TransformTable.from_payload(bytes(payload[:22]), 1, 3, TAG_RTTC)


def test_the_encoder_writes_rttc_with_its_steps_on_the_grid():
    animation = sample_animation(12, ring_count=12, side_count=8)
    data = rtcodec.encode(animation, tol=0.01)
    info = rtcodec.inspect(data)
    assert (
        "RTTC" in info["bytes_per_tag"]
        and "RTTB" not in info["bytes_per_tag"]
        and info["format_version"] == f"{VERSION_MAJOR}.{VERSION_MINOR}"
    )
    decoded = rtcodec.decode(data, smooth=False).vertices
    assert np.linalg.norm(decoded - animation.vertices, axis=2).max() <= 0.01


def test_the_encoder_falls_back_to_rttb_for_steps_without_codes(monkeypatch):
    """Steps off the grid (here: the rounding switched off) go to an RTTB chunk, which decodes the same way."""
    import rtcodec.rt.quantize as quantize

    animation = sample_animation(12, ring_count=12, side_count=8)
    # without the fit search, whose choice of window weighs bytes against error, the pieces are the same
    compact = rtcodec.encode(animation, tol=0.01, fit_search=False)
    monkeypatch.setattr(
        quantize, "representable_rotation_steps", lambda steps, translation_step: steps * (1 - 2.0**-20)
    )
    plain = rtcodec.encode(animation, tol=0.01, fit_search=False)
    info = rtcodec.inspect(plain)
    assert "RTTB" in info["bytes_per_tag"] and "RTTC" not in info["bytes_per_tag"]
    assert info["bytes_per_tag"]["RTTB"] > rtcodec.inspect(compact)["bytes_per_tag"]["RTTC"]
    decoded = rtcodec.decode(plain, smooth=False).vertices
    assert np.linalg.norm(decoded - animation.vertices, axis=2).max() <= 0.01
