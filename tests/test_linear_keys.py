"""Linear keys (spec 4.5, key_interpolation 1): decoding, the one-block look-ahead rule, the encoder's choice."""

from __future__ import annotations

import io

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from synthetic import rigid_bodies

import rtcodec
from rtcodec import metrics
from rtcodec.errors import CorruptDataError, InvalidArgumentError, UnsupportedVersionError
from rtcodec.format.chunks import LabelRecord, TransformTable
from rtcodec.format.constants import KEYS_HELD, KEYS_LINEAR, TAG_RTTB
from rtcodec.format.framing import build_chunk, parse_chunk
from rtcodec.rt.basis import RigidBasis, rotation_matrices
from rtcodec.rt.interpolate import MAX_SPAN_FRAME_COUNT, linear_keys
from rtcodec.rt.quantize import key_frames_from_mask, piece_pivots
from rtcodec.stream.window import WindowDecoder

_INTERPOLATION_OFFSET = 19


def _window(base, labels, table: TransformTable, frame_count: int) -> WindowDecoder:
    label = LabelRecord(0, frame_count, labels, table.piece_count)
    return WindowDecoder(label, parse_chunk(build_chunk(TAG_RTTB, table.to_payload(), critical=True)), None, base)


def _expected(base, labels, table: TransformTable, frame_count: int) -> np.ndarray:
    """spec 4.5's formulas through RigidBasis.reconstruct (an independent path: per-frame Rodrigues, no sparse
    product)."""
    offsets, key_frames = key_frames_from_mask(table.change_mask)
    piece_of_key = np.repeat(np.arange(table.piece_count), np.diff(offsets))
    basis = RigidBasis(
        base=base,
        frame_count=frame_count,
        labels=labels,
        pivots=piece_pivots(base, labels, table.piece_count),
        key_offsets=offsets,
        key_frames=key_frames,
        rotvecs=table.rotation_ints * table.rotation_steps[piece_of_key][:, None],
        translations=table.translation_ints * table.translation_step,
        small_vertices=np.zeros(0, dtype=np.int32),
        small_displacements=np.zeros((frame_count, 0, 3)),
        linear=table.key_interpolation == KEYS_LINEAR,
    )
    return basis.reconstruct()


@st.composite
def linear_tables(draw):
    """Random linear-key tables that keep the look-ahead rule, over two small pieces, with several blocks."""
    frame_count = draw(st.integers(2, 40))
    block = draw(st.integers(2, 8))
    piece_count = 2
    mask = np.zeros((piece_count, frame_count - 1), dtype=bool)
    for piece in range(piece_count):
        frame = 0
        while True:  # the next key within the block after this key's, or no more keys
            limit = (frame // block + 2) * block - 1
            if frame >= frame_count - 1 or draw(st.booleans()) and draw(st.booleans()):
                break
            frame = draw(st.integers(frame + 1, min(limit, frame_count - 1)))
            mask[piece, frame - 1] = True
    key_count = piece_count + int(mask.sum())
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    rotations = rng.integers(-2000, 2000, size=(key_count, 3))
    translations = rng.integers(-500, 500, size=(key_count, 3))
    order = draw(st.sampled_from([1, 2]))
    table = TransformTable(
        1e-2, np.array([1e-3, 2e-3]), mask, rotations, translations, order, block, key_interpolation=KEYS_LINEAR
    )
    return table, frame_count


BASE = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [3, 0, 1], [4, 0, 1], [3, 1, 2]])
LABELS = np.array([0, 0, 0, 1, 1, 1], dtype=np.int32)


@given(linear_tables())
def test_linear_keys_decode_as_the_spec_says_streamed_and_random_access(case):
    table, frame_count = case
    window = _window(BASE, LABELS, table, frame_count)
    streamed = np.stack(list(window.iter_frames()))
    np.testing.assert_allclose(streamed, _expected(BASE, LABELS, table, frame_count), rtol=0, atol=1e-5)
    for index in range(frame_count):
        np.testing.assert_array_equal(window.frame(index), streamed[index])


def test_linear_keys_interpolate_between_keys_and_hold_after_the_last():
    """One piece: x moves 0 -> 10 -> 10 over keys at frames 0, 4 (then no key): halfway at frame 2, held after 4."""
    mask = np.array([[False, False, False, True, False, False]])
    translations = np.array([[0, 0, 0], [10, 0, 0]])
    base, labels = BASE[:3], LABELS[:3]
    for interpolation, expected_x in (
        (KEYS_LINEAR, [0, 2.5, 5, 7.5, 10, 10, 10]),
        (KEYS_HELD, [0, 0, 0, 0, 10, 10, 10]),
    ):
        table = TransformTable(
            1.0,
            np.array([1e-3]),
            mask,
            np.zeros((2, 3), dtype=np.int64),
            translations,
            1,
            16,
            key_interpolation=interpolation,
        )
        frames = np.stack(list(_window(base, labels, table, 7).iter_frames()))
        np.testing.assert_array_equal(frames[:, 1, 0] - 1.0, expected_x)


def _late_key_payload(interpolation: int) -> bytes:
    # keys of one piece at frames 0 and 5 with blocks of 2 frames: block 0, then block 2
    mask = np.array([[False, False, False, False, True]])
    return TransformTable(
        1.0,
        np.array([1e-3]),
        mask,
        np.zeros((2, 3), dtype=np.int64),
        np.array([[0, 0, 0], [6, 0, 0]]),
        1,
        2,
        key_interpolation=interpolation,
    ).to_payload()


def test_a_key_more_than_one_block_ahead_is_rejected():
    with pytest.raises(InvalidArgumentError, match="more than one block ahead"):
        _late_key_payload(KEYS_LINEAR)
    payload = bytearray(_late_key_payload(KEYS_HELD))  # legal with held keys
    TransformTable.from_payload(bytes(payload), 1, 6)
    payload[_INTERPOLATION_OFFSET] = KEYS_LINEAR
    with pytest.raises(CorruptDataError, match="more than one block ahead"):
        TransformTable.from_payload(bytes(payload), 1, 6)
    chunk = parse_chunk(build_chunk(TAG_RTTB, bytes(payload), critical=True))
    window = WindowDecoder(LabelRecord(0, 6, LABELS[:3], 1), chunk, None, BASE[:3])
    with pytest.raises(CorruptDataError, match="more than one block ahead"):
        list(window.iter_frames())


def test_unknown_key_interpolation_is_unsupported():
    payload = bytearray(_late_key_payload(KEYS_HELD))
    payload[_INTERPOLATION_OFFSET] = 2
    with pytest.raises(UnsupportedVersionError, match="key_interpolation"):
        TransformTable.from_payload(bytes(payload), 1, 6)


def _spinning_piece(frame_count: int, stop_at: int | None = None) -> tuple[RigidBasis, np.ndarray]:
    """One 16-vertex grid spinning at constant speed (then still from ``stop_at``), as a held basis that keys every
    frame."""
    animation = rigid_bodies(1, frame_count, seed=3)
    frames = animation.vertices.astype(np.float64)
    if stop_at is not None:
        frames[stop_at:] = frames[stop_at]
    base = frames[0]
    labels = np.zeros(len(base), dtype=np.int32)
    pivot = base.mean(axis=0, keepdims=True)
    from rtcodec.rt.basis import rotation_vectors
    from rtcodec.rt.kabsch import fit_rigid

    rotations, source, target = fit_rigid(base, frames)
    translations = np.einsum("fij,fj->fi", rotations, pivot - source) + target - pivot
    basis = RigidBasis(
        base=base,
        frame_count=frame_count,
        labels=labels,
        pivots=pivot,
        key_offsets=np.array([0, frame_count]),
        key_frames=np.arange(frame_count, dtype=np.int32),
        rotvecs=rotation_vectors(rotations),
        translations=translations,
        small_vertices=np.zeros(0, dtype=np.int32),
        small_displacements=np.zeros((frame_count, 0, 3)),
    )
    return basis, frames


def test_linear_keys_follow_steady_motion_with_few_keys_within_tol():
    basis, frames = _spinning_piece(100)
    tol = 1e-3
    linear = linear_keys(basis, frames, tol_squared=tol**2, metric="max", block_frame_count=16)
    linear.check()
    gaps = np.diff(linear.key_frames)
    assert (
        linear.linear and linear.key_count <= 100 // 16 + 2
    )  # steady motion: keys only where forced (a key per block)
    assert gaps.max() <= MAX_SPAN_FRAME_COUNT
    assert np.all(linear.key_frames[1:] // 16 - linear.key_frames[:-1] // 16 <= 1)  # the decoder's look-ahead
    assert np.linalg.norm(linear.reconstruct() - frames, axis=2).max() <= tol


def test_a_piece_that_stops_holds_its_last_key():
    basis, frames = _spinning_piece(60, stop_at=20)
    linear = linear_keys(basis, frames, tol_squared=1e-6, metric="max", block_frame_count=16)
    assert linear.key_frames.max() <= 20  # no key after the motion stops (held to the end)
    assert np.linalg.norm(linear.reconstruct() - frames, axis=2).max() <= 1e-3


def test_encoder_picks_linear_keys_for_smooth_motion_and_keeps_the_bound():
    animation = rigid_bodies(3, 60, seed=5)
    data = rtcodec.encode(animation, tol=0.01, mesh_codec="raw")
    windows = rtcodec.inspect(data)["windows"]
    assert [w["keys_between"] for w in windows] == ["linear"]
    assert (
        windows[0]["keys"] < windows[0]["pieces"] * 10
    )  # a held key per piece would be needed on most of the 60 frames
    decoded = rtcodec.decode(data, smooth=False).vertices
    assert metrics.max_error(animation.vertices, decoded) <= 0.01
    with rtcodec.open(io.BytesIO(data), smooth=False) as reader:
        for index in (59, 0, 31, 17):
            np.testing.assert_array_equal(reader.frame(index), decoded[index])
    held = rtcodec.encode(animation, tol=0.01, mesh_codec="raw", jobs=1)
    assert held == data  # deterministic


def test_keys_chosen_on_sentinel_vertices_are_checked_on_every_vertex():
    """A 49-vertex plate spinning steadily; 8 vertices jump off at frame 10 and 12 others (less, so not
    among the 8 worst) at frame 20. The search sees only each piece's worst and outermost vertices, so
    frame 20 is found by the check on every vertex, which splits the segment there."""
    from synthetic import grid_mesh

    from rtcodec.rt.basis import rotation_vectors
    from rtcodec.rt.kabsch import fit_rigid

    base, _ = grid_mesh(7, 7)
    centre = base.mean(axis=0)
    frames = np.stack([(base - centre) @ rotation_matrices(np.array([0, 0, 0.02 * i])).T + centre for i in range(40)])
    inner = np.flatnonzero(
        (np.abs(base[:, 0] - 3) <= 2) & (np.abs(base[:, 1] - 3) <= 2)
    )  # 25 vertices away from the rim
    big, small = inner[:8], inner[8:20]
    frames[10, big, 2] += 3e-3
    frames[20, small, 2] += 2e-3
    rotations, source, target = fit_rigid(base, frames)
    pivot = base.mean(axis=0, keepdims=True)
    basis = RigidBasis(
        base=base,
        frame_count=40,
        labels=np.zeros(49, dtype=np.int32),
        pivots=pivot,
        key_offsets=np.array([0, 40]),
        key_frames=np.arange(40, dtype=np.int32),
        rotvecs=rotation_vectors(rotations),
        translations=np.einsum("fij,fj->fi", rotations, pivot - source) + target - pivot,
        small_vertices=np.zeros(0, dtype=np.int32),
        small_displacements=np.zeros((40, 0, 3)),
    )
    tol = 1e-3
    linear = linear_keys(basis, frames, tol_squared=tol**2, metric="max", block_frame_count=16)
    errors = np.linalg.norm(linear.reconstruct() - frames, axis=2).max(axis=1)
    between = np.setdiff1d(np.arange(40), linear.key_frames)
    assert 20 in linear.key_frames and 10 in linear.key_frames
    assert errors[between].max() <= tol


@pytest.mark.parametrize("first_frame, tol", [(0, 0.2), (50, 0.1)])
def test_held_or_linear_keeps_the_smaller_size_times_e2_within_tol(first_frame, tol):
    """The encoder decodes both candidates and keeps, of those within tol, the one with the least
    bytes x e2 (the rule of bone bases), not the fewer bytes. On these 40 chicken frames linear keys
    cost more bytes than held keys but lower e2 by more: they are kept."""
    from conftest import shared_path

    from rtcodec.rt.interpolate import LINEAR_FIT_SHARE
    from rtcodec.rt.quantize import split_budget
    from rtcodec.stream.table_choice import block_frame_count_for
    from rtcodec.stream.window_search import (
        WindowSettings,
        held_or_linear,
        rate_distortion,
        segment_pieces,
        written_window,
    )

    with np.load(shared_path("anim", "chicken-crossing", "chickenCrossing.npz")) as archive:
        frames = archive["vertices"][first_frame : first_frame + 40].astype(np.float64)
        base, faces = archive["vertices"][0].astype(np.float64), archive["faces"]
    budget = split_budget(tol, "max", float(np.abs(frames).max()))
    settings = WindowSettings(base=base, faces=faces, tol=tol)
    basis = segment_pieces(frames, budget, settings)
    linear_basis = linear_keys(
        basis,
        frames,
        tol_squared=(LINEAR_FIT_SHARE * budget.fit) ** 2,
        metric="max",
        block_frame_count=block_frame_count_for(basis.piece_count),
    )
    held, linear = (written_window(b, frames, budget, settings)[0] for b in (basis, linear_basis))
    assert held.max_error <= tol and linear.max_error <= tol
    assert linear.size > held.size and rate_distortion(linear) < rate_distortion(held)  # the two rules disagree here
    chosen, errors = held_or_linear(basis, frames, budget, settings)
    assert (chosen.label_chunk, chosen.table_chunk, chosen.small_chunk) == (
        linear.label_chunk,
        linear.table_chunk,
        linear.small_chunk,
    )
    assert chosen.key_count == linear_basis.key_count and errors.max() == chosen.max_error
