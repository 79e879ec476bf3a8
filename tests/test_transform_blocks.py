"""RTTB and RTTC blocks (spec 4.5, 4.5.1): byte layout, round trips for any block size, and the streaming parse."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rtcodec.errors import CorruptDataError, RtbFormatError
from rtcodec.format.chunks import TransformReader, TransformTable, representable_rotation_steps
from rtcodec.format.framing import build_chunk, parse_chunk
from rtcodec.format.intcode import ByteCursor
from rtcodec.stream.table_choice import chosen_transform_table


def _one_piece_table(order: int, block_frame_count: int) -> TransformTable:
    # one piece, keys at frames 0, 1 and 2 whose rx is 5, 7, 10 (every other component 0)
    rotation = np.array([[5, 0, 0], [7, 0, 0], [10, 0, 0]])
    return TransformTable(
        0.5,
        np.array([0.25]),
        np.array([[True, True]]),
        rotation,
        np.zeros((3, 3), dtype=np.int64),
        order,
        block_frame_count,
    )


def test_bytes_match_the_spec_example():
    """spec 4.5's worked example: order 2 residuals 5, 2, 1; blocks of 2 frames."""
    payload = _one_piece_table(2, 2).to_payload()
    fixed = (
        struct.pack("<IIdBHB", 1, 3, 0.5, 2, 2, 0) + struct.pack("<d", 0.25) + bytes([1, 0])
    )  # references: width 1, none
    block0 = bytes([0b1]) + bytes([10, 4]) + bytes(10)  # mask of frame 1; rx zigzag(5), zigzag(2); 5 more planes of 2
    block1 = bytes([0b1]) + bytes([2]) + bytes(5)  # mask of frame 2; rx zigzag(1); 5 more planes of 1
    assert payload == fixed + block0 + block1


def test_order_1_and_one_block():
    payload = _one_piece_table(1, 16).to_payload()
    fixed = struct.pack("<IIdBHB", 1, 3, 0.5, 1, 16, 0) + struct.pack("<d", 0.25) + bytes([1, 0])
    assert payload == fixed + bytes([0b11]) + bytes([10, 4, 6]) + bytes(15)


@st.composite
def tables(draw):
    piece_count = draw(st.integers(0, 5))
    frame_count = draw(st.integers(1, 30))
    mask = np.array(
        draw(
            st.lists(st.booleans(), min_size=piece_count * (frame_count - 1), max_size=piece_count * (frame_count - 1))
        ),
        dtype=bool,
    )
    mask = mask.reshape(piece_count, frame_count - 1)
    key_count = piece_count + int(mask.sum())
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    scale = draw(st.sampled_from([3, 1000, 1 << 40]))
    ints = rng.integers(-scale, scale, size=(key_count, 6))
    order = draw(st.sampled_from([None, 1, 2]))  # None: the encoder chooses
    block = draw(st.integers(1, frame_count + 3))
    references = None
    pairs = None
    if draw(st.booleans()):  # an explicit forest: each piece refers to an earlier one or none
        references = np.array([draw(st.integers(-1, q - 1)) for q in range(piece_count)], dtype=np.int32)
    else:  # let the encoder choose among random mesh neighbours; correlated translations make it pick some
        pairs = rng.integers(0, max(piece_count, 1), size=(2 * piece_count, 2))
        ints[:, 3:] = ints[:1, 3:] + rng.integers(-3, 3, size=(key_count, 3)) if key_count else ints[:, 3:]
    steps = rng.uniform(1e-5, 1e-3, piece_count)
    compact = draw(st.booleans())  # RTTC (spec 4.5.1): the steps on its codes' grid
    if compact:
        steps = representable_rotation_steps(steps, 1e-3)
    if references is None:
        table, _ = chosen_transform_table(
            1e-3,
            steps,
            mask,
            ints[:, :3],
            ints[:, 3:],
            piece_pairs=pairs,
            compact_steps=compact,
            block_frame_count=block,
            predictor_order=order,
        )
    else:
        table = TransformTable(
            1e-3, steps, mask, ints[:, :3], ints[:, 3:], order or 1, block, references, compact_steps=compact
        )
    return table, frame_count


def _assert_same(parsed: TransformTable, table: TransformTable) -> None:
    np.testing.assert_array_equal(parsed.change_mask, table.change_mask)
    np.testing.assert_array_equal(parsed.rotation_ints, table.rotation_ints)
    np.testing.assert_array_equal(parsed.translation_ints, table.translation_ints)
    np.testing.assert_array_equal(parsed.rotation_steps, table.rotation_steps)
    assert parsed.block_frame_count == table.block_frame_count
    assert parsed.tag == table.tag


@given(tables())
def test_round_trip_for_any_block_size(case):
    table, frame_count = case
    payload = table.to_payload()
    _assert_same(TransformTable.from_payload(payload, table.piece_count, frame_count, table.tag), table)


@given(tables())
def test_streaming_blocks_from_a_zstd_chunk_equal_the_table(case):
    """Blocks read from the compressed chunk, one at a time, hold exactly the keys starting in them."""
    table, frame_count = case
    chunk = parse_chunk(build_chunk(table.tag, table.to_payload(), critical=True))
    reader = chunk.reader()
    stream = TransformReader(reader, chunk.header.decoded_size, table.piece_count, frame_count, chunk.tag)
    offsets = table.key_offsets()
    values = np.concatenate([table.rotation_ints, table.translation_ints], axis=1)
    seen = 0
    next_frame = 0
    for block in stream.blocks():
        assert block.first_frame == next_frame
        next_frame += block.frame_count
        assert np.all((block.key_frames >= block.first_frame) & (block.key_frames < next_frame))
        for piece, key_frame, value in zip(block.pieces, block.key_frames, block.values, strict=False):
            keys = (
                offsets[piece]
                + np.flatnonzero(np.concatenate([[True], table.change_mask[piece]])[: key_frame + 1]).size
                - 1
            )
            np.testing.assert_array_equal(value, values[keys])
        seen += block.pieces.size
    assert next_frame == frame_count and seen == table.key_count
    reader.close()


def test_block_frame_count_zero_is_corrupt():
    payload = bytearray(_one_piece_table(1, 2).to_payload())
    payload[17:19] = (0).to_bytes(2, "little")
    with pytest.raises(CorruptDataError, match="block_frame_count"):
        TransformTable.from_payload(bytes(payload), 1, 3)


@pytest.mark.parametrize("key_count", [2, 4])
def test_key_count_must_match_the_masks(key_count):
    payload = bytearray(_one_piece_table(1, 2).to_payload())
    payload[4:8] = key_count.to_bytes(4, "little")
    with pytest.raises(RtbFormatError):
        TransformTable.from_payload(bytes(payload), 1, 3)


def test_payload_reader_varints_across_reads():
    """read_varints and read_exact interleave on a zstd payload whose varints span many stream reads."""
    from rtcodec.format.intcode import pack_varints

    rng = np.random.default_rng(5)
    first = rng.integers(-(1 << 50), 1 << 50, 7000)
    second = rng.integers(-100, 100, 9000)
    payload = b"ab" + pack_varints(first) + b"cd" + pack_varints(second)
    for zstd_level in (19, None):
        chunk = parse_chunk(build_chunk(b"TEST", payload, critical=False, zstd_level=zstd_level))
        reader = chunk.reader()
        assert reader.read_exact(2) == b"ab"
        np.testing.assert_array_equal(reader.read_varints(first.size, field="first"), first)
        assert reader.read_exact(2) == b"cd"
        np.testing.assert_array_equal(reader.read_varints(second.size, field="second"), second)
        reader.close()
        reader = chunk.reader()
        reader.read_exact(2)
        with pytest.raises(CorruptDataError, match="varints run past"):
            reader.read_varints(first.size + second.size + 10, field="too many")
    cursor = ByteCursor(payload, "TEST")
    cursor.read_exact(2)
    np.testing.assert_array_equal(cursor.read_varints(first.size, field="first"), first)


def _two_piece_payload(references) -> bytes:
    table = TransformTable(
        0.5,
        np.array([0.25, 0.5]),
        np.zeros((2, 2), dtype=bool),
        np.zeros((2, 3), dtype=np.int64),
        np.array([[10, 20, 30], [11, 19, 33]]),
        1,
        16,
        np.array(references, dtype=np.int32),
    )
    return table.to_payload()


def test_translation_reference_stores_the_difference():
    """spec 4.5: piece 1 refers to piece 0, so its stored tx ty tz are (11-10, 19-20, 33-30)."""
    payload = _two_piece_payload([-1, 0])
    fixed = struct.pack("<IIdBHB", 2, 2, 0.5, 1, 16, 0) + struct.pack("<dd", 0.25, 0.5) + bytes([1, 0, 1])
    planes = (
        bytes([0]) + bytes(2) * 3 + bytes([20, 2]) + bytes([40, 1]) + bytes([60, 6])
    )  # empty mask; rx ry rz; tx ty tz zigzag 10, 1 / 20, -1 / 30, 3
    assert payload == fixed + planes
    parsed = TransformTable.from_payload(payload, 2, 3)
    np.testing.assert_array_equal(parsed.translation_ints, [[10, 20, 30], [11, 19, 33]])
    np.testing.assert_array_equal(parsed.references, [-1, 0])


@pytest.mark.parametrize("stored, match", [([0, 3], "out of range"), ([0, 2], "itself"), ([2, 1], "loop")])
def test_bad_translation_references(stored, match):
    payload = bytearray(_two_piece_payload([-1, -1]))
    offset = 20 + 16 + 1
    payload[offset : offset + 2] = bytes(stored)
    with pytest.raises(CorruptDataError, match=match):
        TransformTable.from_payload(bytes(payload), 2, 3)


def test_reference_chains_longer_than_the_limit_are_corrupt():
    from rtcodec.format.chunks import MAX_REFERENCE_DEPTH, reference_depths

    chain = np.arange(-1, MAX_REFERENCE_DEPTH)  # piece q refers to q - 1: depths 0 .. MAX
    np.testing.assert_array_equal(reference_depths(chain), np.arange(MAX_REFERENCE_DEPTH + 1))
    assert reference_depths(np.arange(-1, MAX_REFERENCE_DEPTH + 1)) is None
    assert reference_depths(np.array([1, 0])) is None


@given(st.integers(0, 40), st.integers(1, 70), st.integers(1, 20))
def test_mask_size_formula_matches_the_blocks(piece_count, frame_count, block_frame_count):
    from rtcodec.format.chunks.table import _block_ranges, _mask_size

    walked = sum(
        (piece_count * (end - max(start, 1)) + 7) // 8 for start, end in _block_ranges(frame_count, block_frame_count)
    )
    assert _mask_size(piece_count, frame_count, block_frame_count) == walked


def test_a_window_declaring_2_24_frames_is_rejected_without_walking_its_blocks():
    import tracemalloc

    payload = _one_piece_table(1, 1).to_payload()
    tracemalloc.start()
    with pytest.raises(CorruptDataError, match="too short"):
        TransformTable.from_payload(payload, 1, 1 << 24)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 1 << 20
