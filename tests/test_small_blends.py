"""Small vertices predicted by a blend of two pieces' motions (spec 4.6): layout, checks, decoding, the encoder's
choice."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse import csgraph

import rtcodec
from rtcodec import metrics
from rtcodec.errors import CorruptDataError
from rtcodec.format.chunks import LabelRecord, SmallTable, TransformTable
from rtcodec.format.constants import BLEND_STEPS, TAG_RTTB, TAG_SMAL
from rtcodec.format.framing import build_chunk, parse_chunk
from rtcodec.rt.basis import rotation_matrices
from rtcodec.stream.window import WindowDecoder


def _table(references, second, weights, coding=0) -> SmallTable:
    ints = np.arange(2 * len(references) * 3).reshape(2, len(references), 3)
    return SmallTable(
        coding, 0.25, np.array(references, dtype=np.int32), ints, np.array(second, dtype=np.int32), np.array(weights)
    )


def test_blends_round_trip():
    table = _table([0, 1, -1], [1, -1, -1], [5, 0, 0])
    parsed = SmallTable.from_payload(table.to_payload(), 3, 2, 2)
    np.testing.assert_array_equal(parsed.references, [0, 1, -1])
    np.testing.assert_array_equal(parsed.second_references, [1, -1, -1])
    np.testing.assert_array_equal(parsed.blend_weights, [5, 0, 0])
    np.testing.assert_array_equal(parsed.ints, table.ints)


@pytest.mark.parametrize(
    "references, second, weights, match",
    [
        ([-1], [0], [5], "second reference needs a first"),
        ([1], [1], [5], "different"),
        ([0], [1], [0], "blend weight"),
        ([0], [1], [BLEND_STEPS], "blend weight"),
        ([0], [-1], [3], "blend weight"),
        ([0], [2], [3], "out of range"),
    ],
)
def test_bad_blends_are_corrupt(references, second, weights, match):
    with pytest.raises(CorruptDataError, match=match):
        SmallTable.from_payload(_table(references, second, weights).to_payload(), 1, 2, 2)


def test_exact_small_vertices_cannot_blend():
    with pytest.raises(CorruptDataError, match="exact small vertices"):
        SmallTable.from_payload(_table([-1], [0], [0], coding=1).to_payload(), 1, 2, 2)


def test_a_blended_small_vertex_decodes_as_the_spec_says():
    """Two one-key pieces (A turned about z, B shifted); small vertex 6 is 5/16 A's motion plus 11/16 B's, plus its
    residual."""
    base = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [3, 0, 0], [4, 0, 0], [3, 1, 0], [2, 0.5, 0]])
    labels = np.array([0, 0, 0, 1, 1, 1, -1], dtype=np.int32)
    rotation_steps = np.array([0.01, 0.01])
    rotations = np.array([[0, 0, 30], [0, 0, 0]])
    translations = np.array([[0, 0, 0], [0, 40, 0]])
    table = TransformTable(0.05, rotation_steps, np.zeros((2, 0), dtype=bool), rotations, translations, 1, 16)
    small = SmallTable(
        0, 0.125, np.array([0], dtype=np.int32), np.array([[[1, 2, 3]]]), np.array([1], dtype=np.int32), np.array([5])
    )
    window = WindowDecoder(
        LabelRecord(0, 1, labels, 2),
        parse_chunk(build_chunk(TAG_RTTB, table.to_payload(), critical=True)),
        parse_chunk(build_chunk(TAG_SMAL, small.to_payload(), critical=True)),
        base,
    )
    frame = np.stack(list(window.iter_frames()))[0]
    pivot_a = base[:3].mean(axis=0)
    moved_a = rotation_matrices(np.array([0, 0, 0.3])) @ (base[6] - pivot_a) + pivot_a
    moved_b = base[6] + np.array([0, 2.0, 0])
    expected = 5 / 16 * moved_a + 11 / 16 * moved_b + 0.125 * np.array([1, 2, 3])
    np.testing.assert_allclose(frame[6], expected, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(window.frame(0), frame)


def test_encoder_blends_skin_between_two_rigid_parts():
    """Two rigid bars turning apart, joined by a strip of "skin" vertices that follow both in proportion:
    the encoder predicts the skin by blends, which makes its small table smaller than one piece's motion would."""
    from rtcodec.rt.quantize import _rigid_part, quantise_basis, quantise_small, reference_positions, split_budget
    from rtcodec.stream.window_search import WindowSettings, segment_pieces

    xs = np.arange(11, dtype=np.float64)
    base = np.stack([np.repeat(xs, 2), np.tile([0.0, 1.0], 11), np.zeros(22)], axis=1)
    faces = np.array(
        [[2 * i, 2 * i + 2, 2 * i + 1] for i in range(10)] + [[2 * i + 1, 2 * i + 2, 2 * i + 3] for i in range(10)],
        dtype=np.int32,
    )
    frames = []
    for step in range(40):
        angle = 0.02 * step
        left = rotation_matrices(np.array([0, 0, angle]))
        right = rotation_matrices(np.array([0, 0, -angle]))
        moved_left = (base - [0, 0, 0]) @ left.T
        moved_right = (base - [10, 0, 0]) @ right.T + [10, 0, 0]
        share = np.clip((base[:, 0] - 3) / 4, 0, 1)[:, None]  # x <= 3: left bar, x >= 7: right bar, between: skin
        frames.append((1 - share) * moved_left + share * moved_right)
    frames = np.array(frames)
    budget = split_budget(0.002, "max", float(np.abs(frames).max()))
    basis = segment_pieces(frames, budget, WindowSettings(base=frames[0], faces=faces, tol=0.002))
    assert basis.small_vertex_count > 0
    q = quantise_basis(basis, frames, budget, faces)
    assert (q.small_second_references >= 0).any()
    blended = q.small_second_references >= 0
    assert np.all(q.small_blend_weights[blended] >= 1) and np.all(q.small_blend_weights[blended] < BLEND_STEPS)
    rigid = _rigid_part(q, basis.base)
    single = reference_positions(rigid, basis.small_vertices, q.small_references)  # the blends' first pieces alone
    _, _, single_ints = quantise_small(frames, single, basis.small_vertices, budget)

    def size(ints, second, weights):
        return len(SmallTable(0, q.small_step, q.small_references, ints, second, weights).to_payload())

    assert size(q.small_ints, q.small_second_references, q.small_blend_weights) < size(single_ints, None, None)
    data = rtcodec.encode(rtcodec.Animation(frames.astype(np.float32), faces), tol=0.002)
    assert metrics.max_error(frames, rtcodec.decode(data, smooth=False).vertices) <= 0.002


def test_references_survive_a_batch_of_small_vertices_with_no_piece_nearby(monkeypatch):
    """A strip whose one piece sits at its left end: small vertices more than 4 edge rings away have
    no candidate; with batches of one vertex, such a batch holds no candidate at all (it once raised
    IndexError) and those vertices keep no reference, while the piece's neighbours take it."""
    from rtcodec.rt import quantize
    from rtcodec.rt.basis import RigidBasis

    xs = np.arange(11, dtype=np.float64)
    base = np.stack([np.repeat(xs, 2), np.tile([0.0, 1.0], 11), np.zeros(22)], axis=1)
    faces = np.array(
        [[2 * i, 2 * i + 2, 2 * i + 1] for i in range(10)] + [[2 * i + 1, 2 * i + 2, 2 * i + 3] for i in range(10)],
        dtype=np.int32,
    )
    frame_count = 4
    shift = np.zeros((frame_count, 1, 3))
    shift[:, 0, 1] = np.arange(frame_count) * 0.5
    frames = base[None] + shift
    labels = np.full(22, -1, dtype=np.int32)
    labels[:3] = 0
    small = np.flatnonzero(labels < 0).astype(np.int32)
    basis = RigidBasis(
        base=base,
        frame_count=frame_count,
        labels=labels,
        pivots=base[:3].mean(axis=0, keepdims=True),
        key_offsets=np.array([0, frame_count]),
        key_frames=np.arange(frame_count, dtype=np.int32),
        rotvecs=np.zeros((frame_count, 3)),
        translations=shift[:, 0],
        small_vertices=small,
        small_displacements=frames[:, small] - base[small][None],
    )
    monkeypatch.setattr(quantize, "_CANDIDATE_BATCH_SIZE", 1)
    references, second, weights = quantize.choose_references(basis, frames, faces)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    graph = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(22, 22))
    hops = csgraph.shortest_path(graph, directed=False, unweighted=True, indices=[0, 1, 2]).min(axis=0)
    near = hops[small] <= 4  # the candidates: pieces with a vertex within 4 edges
    assert near.any() and not near.all()
    np.testing.assert_array_equal(references[near], 0)
    np.testing.assert_array_equal(references[~near], -1)
    assert (second == -1).all() and (weights == 0).all()


def test_rotation_steps_serve_blended_vertices_by_their_weight():
    """With fixed references, a piece's rotation step is fine enough for its members and for each
    small vertex it predicts at w times that vertex's distance (w its share of the blend):
    qr = qt / max(member radius, w d), rounded down to a 2-byte code."""
    from rtcodec.format.chunks import representable_rotation_steps
    from rtcodec.rt.basis import RigidBasis
    from rtcodec.rt.quantize import piece_pivots, quantise_basis, split_budget

    base = np.array([[0.0, 0, 0], [0.1, 0, 0], [10.0, 0, 0], [10.1, 0, 0], [4.0, 0, 0], [2.0, 0, 0]])
    labels = np.array([0, 0, 1, 1, -1, -1], dtype=np.int32)
    frame_count = 3
    frames = np.repeat(base[None], frame_count, axis=0)
    small = np.array([4, 5], dtype=np.int32)
    basis = RigidBasis(
        base=base,
        frame_count=frame_count,
        labels=labels,
        pivots=piece_pivots(base, labels, 2),
        key_offsets=np.array([0, frame_count, 2 * frame_count]),
        key_frames=np.tile(np.arange(frame_count, dtype=np.int32), 2),
        rotvecs=np.zeros((2 * frame_count, 3)),
        translations=np.zeros((2 * frame_count, 3)),
        small_vertices=small,
        small_displacements=np.zeros((frame_count, 2, 3)),
    )
    budget = split_budget(0.05, "max", 10.1)
    # vertex 4: a quarter piece 0, three quarters piece 1; vertex 5: piece 0 alone
    references = (np.array([0, 0], dtype=np.int32), np.array([1, -1], dtype=np.int32), np.array([4, 0], dtype=np.int32))
    q = quantise_basis(basis, frames, budget, references=references)
    pivots = piece_pivots(base, labels, 2)
    reach = np.array([max(0.05, 0.25 * 3.95, 1.0 * 1.95), max(0.05, 0.75 * 6.05)])
    expected = representable_rotation_steps(q.translation_step / reach, q.translation_step)
    assert np.allclose(pivots[:, 0], [0.05, 10.05])
    np.testing.assert_array_equal(q.rotation_steps, expected)
