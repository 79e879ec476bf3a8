"""SMAL coding 3: small vertices' predictors range-coded over the base mesh's graph (spec/rtb-v1.md
4.6.2, rtcodec.graph.predictors)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import rtcodec
from rtcodec import metrics
from rtcodec.errors import CorruptDataError, RtbFormatError, TruncatedError, UnsupportedVersionError
from rtcodec.format.chunks import SmallTable
from rtcodec.format.constants import BLEND_STEPS, SMALL_CODING_GRAPH, SMALL_CODING_SECTIONS
from rtcodec.graph.labels import LabelGraph
from rtcodec.graph.predictors import decode_predictors, encode_predictors
from rtcodec.mesh.rangecoder import AdaptiveModel, RangeEncoder

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tools"))
from make_vectors import bending_grid  # noqa: E402  (the golden vector's animation: skin between two bars)


def path_graph() -> LabelGraph:
    """Spec 4.6.2's example: four vertices in a row (edges 0-1, 1-2, 2-3, from degenerate faces)."""
    positions = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]])
    return LabelGraph(positions, np.array([[0, 1, 1], [1, 2, 2], [2, 3, 3]]))


def spec_models():
    return (
        [AdaptiveModel(5) for _ in range(5)],
        [AdaptiveModel(6) for _ in range(25)],
        [AdaptiveModel(15) for _ in range(16)],
    )


def test_the_spec_example_decodes_as_the_text_says():
    """The stream written symbol by symbol with the models the text names decodes to its arrays,
    and the encoder writes exactly that stream."""
    first, second, weight = spec_models()
    encoder = RangeEncoder()
    encoder.encode(first[1], 0)  # vertex 1: one candidate (piece 0), rank 0
    encoder.encode(second[0], 5)  # no second candidate: d = 0, f = 0; escape
    encoder.encode_bits(2, 2)  # raw(bits(2)) = 2: ref2 = 1
    encoder.encode(weight[0], 11)  # no coded neighbour blends (0, 1): k = 12
    encoder.encode(first[2], 0)  # vertex 2: candidates 0 (vertex 1's ref), 1 (vertex 3's label)
    encoder.encode(second[5 * 1 + 0], 1)  # candidate b_0 = 1
    encoder.encode(weight[12], 6)  # vertex 1 blends (0, 1) with k 12: k = 7
    stream = encoder.finish()
    assert stream.hex(" ") == "30 81 21 46 f4 00"  # as the text prints it
    labels = np.array([0, -1, -1, 1])
    stored = decode_predictors(stream, labels, 2, path_graph(), chunk="SMAL", offset=0)
    np.testing.assert_array_equal(stored[0], [1, 1])
    np.testing.assert_array_equal(stored[1], [2, 2])
    np.testing.assert_array_equal(stored[2], [12, 7])
    assert encode_predictors(np.array([0, 0]), np.array([1, 1]), np.array([12, 7]), labels, 2, path_graph()) == stream


def grid_graph(side: int) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = np.meshgrid(np.arange(side, dtype=np.float64), np.arange(side, dtype=np.float64))
    positions = np.stack([xs.ravel(), ys.ravel(), np.zeros(side * side)], axis=1)
    faces = [[y * side + x, y * side + x + 1, (y + 1) * side + x + 1] for y in range(side - 1) for x in range(side - 1)]
    faces += [
        [y * side + x, (y + 1) * side + x + 1, (y + 1) * side + x] for y in range(side - 1) for x in range(side - 1)
    ]
    return positions, np.array(faces)


def random_predictors(
    rng: np.random.Generator, small_count: int, piece_count: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Predictors that keep the SMAL rules: refs -1 or a piece, a different second piece or -1, weights 1-15 with a
    second."""
    first = rng.integers(-1, piece_count, small_count) if piece_count else np.full(small_count, -1)
    second = np.full(small_count, -1)
    if piece_count > 1:
        offer = rng.integers(0, piece_count, small_count)
        take = (first >= 0) & (offer != first) & (rng.random(small_count) < 0.6)
        second[take] = offer[take]
    weights = np.where(second >= 0, rng.integers(1, BLEND_STEPS, small_count), 0)
    return first, second, weights


@settings(deadline=None)
@given(
    side=st.integers(1, 7),
    piece_count=st.integers(0, 9),
    small_share=st.floats(0, 1),
    seed=st.integers(0, 2**32 - 1),
    twins=st.booleans(),
)
def test_any_predictors_round_trip(side, piece_count, small_share, seed, twins):
    rng = np.random.default_rng(seed)
    positions, faces = grid_graph(side)
    if twins:  # vertices at one position: twin links (spec 4.4.1)
        positions = np.floor(positions / 2)
    labels = rng.integers(0, piece_count, len(positions)) if piece_count else np.full(len(positions), -1)
    labels[rng.random(len(positions)) < small_share] = -1
    graph = LabelGraph(positions, faces.reshape(-1, 3))
    first, second, weights = random_predictors(rng, int((labels < 0).sum()), piece_count)
    stream = encode_predictors(first, second, weights, labels, piece_count, graph)
    stored = decode_predictors(stream, labels, piece_count, graph, chunk="SMAL", offset=0)
    np.testing.assert_array_equal(stored[0], first + 1)
    np.testing.assert_array_equal(stored[1], second + 1)
    np.testing.assert_array_equal(stored[2], weights)


def patch_window(seed: int = 1) -> tuple[LabelGraph, np.ndarray, int, tuple]:
    """A 12 x 12 grid in 4 quadrant pieces with a band of small vertices along their borders that
    blend the two pieces beside them, weights rising across the band: what skin looks like."""
    positions, faces = grid_graph(12)
    x, y = positions[:, 0], positions[:, 1]
    labels = (x >= 6).astype(int) + 2 * (y >= 6)
    band = np.abs(x - 5.5) < 2
    labels[band] = -1
    small = np.flatnonzero(labels < 0)
    left = (y[small] >= 6) * 2
    weights = np.clip(np.round(16 - (x[small] - 3.5) * 3), 1, 15).astype(int)
    rng = np.random.default_rng(seed)
    weights = np.clip(weights + rng.integers(-1, 2, small.size), 1, 15)
    return LabelGraph(positions, faces), labels, 4, (left, left + 1, weights)


def test_predictors_of_skin_cost_far_fewer_bytes_than_zstd_of_the_packed_arrays():
    graph, labels, piece_count, (first, second, weights) = patch_window()
    stream = encode_predictors(first, second, weights, labels, piece_count, graph)
    table = SmallTable(
        0, 0.1, first.astype(np.int32), np.zeros((1, first.size, 3), dtype=np.int64), second.astype(np.int32), weights
    )
    packed_zstd = table.grid_payloads()[1]  # coding 2: its predictors section is the packed arrays in zstd
    predictors_size = int.from_bytes(packed_zstd[17:21], "little")
    assert len(stream) < 0.8 * predictors_size


def test_coding_3_round_trips_through_the_small_reader_and_needs_the_graph():
    graph, labels, piece_count, (first, second, weights) = patch_window()
    rng = np.random.default_rng(5)
    ints = np.cumsum(rng.integers(-1, 2, (6, first.size, 3)) * (rng.random((6, first.size, 1)) < 0.2), axis=0)
    table = SmallTable(
        0,
        0.1,
        first.astype(np.int32),
        ints,
        second.astype(np.int32),
        weights,
        coded_predictors=encode_predictors(first, second, weights, labels, piece_count, graph),
    )
    payloads = table.grid_payloads()
    assert [p[0] for p in payloads] == [0, SMALL_CODING_SECTIONS, SMALL_CODING_GRAPH]
    coded = payloads[2]

    def decoder(data, offset):
        return decode_predictors(data, labels, piece_count, graph, chunk="SMAL", offset=offset)

    parsed = SmallTable.from_payload(coded, first.size, 6, piece_count, decoder)
    reference = SmallTable.from_payload(payloads[1], first.size, 6, piece_count)
    for name in ("references", "second_references", "blend_weights", "ints"):
        np.testing.assert_array_equal(getattr(parsed, name), getattr(reference, name))
    np.testing.assert_array_equal(parsed.references, first)
    assert parsed.to_payload() == coded  # what is read writes back the same bytes
    with pytest.raises(UnsupportedVersionError, match="coding 3 needs the base mesh's graph"):
        SmallTable.from_payload(coded, first.size, 6, piece_count)


def test_a_coding_3_payload_without_coded_predictors_is_refused():
    table = SmallTable(0, 0.1, np.zeros(1, dtype=np.int32), np.zeros((1, 1, 3), dtype=np.int64))
    assert len(table.grid_payloads()) == 2
    with pytest.raises(rtcodec.errors.InvalidArgumentError, match="coded predictors"):
        SmallTable(
            SMALL_CODING_GRAPH, 0.1, np.zeros(1, dtype=np.int32), np.zeros((1, 1, 3), dtype=np.int64)
        ).to_payload()


@pytest.mark.parametrize(
    "first, second, weights",
    [
        ([0, 0], [1, 1], [0, 7]),  # a blend without a weight
        ([0, 0], [1, 1], [16, 7]),  # a weight past 15
        ([-1, 0], [1, 1], [5, 7]),  # a second piece without a first
        ([0, 2], [1, -1], [5, 0]),  # piece 2 of P = 2
        ([0, 0], [0, -1], [5, 0]),  # the same piece twice
        ([0], [1], [5]),  # one small vertex short
    ],
)
def test_the_encoder_refuses_predictors_that_break_the_rules(first, second, weights):
    with pytest.raises(rtcodec.errors.InvalidArgumentError):
        encode_predictors(
            np.array(first), np.array(second), np.array(weights), np.array([0, -1, -1, 1]), 2, path_graph()
        )


def hand_stream(*steps) -> bytes:
    """A stream of ``(model kind, index, symbol)`` or ``("raw", bits, value)`` steps with fresh spec models."""
    models = dict(zip(("first", "second", "weight"), spec_models(), strict=False))
    encoder = RangeEncoder()
    for kind, index, value in steps:
        if kind == "raw":
            encoder.encode_bits(value, index)
        else:
            encoder.encode(models[kind][index], value)
    return encoder.finish()


@pytest.mark.parametrize(
    "steps, match",
    [
        ([("first", 1, 2)], "reference rank past the candidates"),  # vertex 1 has one candidate: ranks 0 and 4 only
        ([("first", 1, 4), ("raw", 2, 3)], "reference piece out of range"),  # stored 3 > P = 2
        ([("first", 1, 0), ("second", 0, 2)], "second reference rank past the candidates"),  # no second candidate
        ([("first", 1, 0), ("second", 0, 5), ("raw", 2, 1)], "must differ from the first"),  # ref2 = 0 = ref
        ([("first", 1, 0), ("second", 0, 5), ("raw", 2, 3)], "second reference piece out of range"),
    ],
)
def test_breaches_of_the_rules_are_corrupt(steps, match):
    with pytest.raises(CorruptDataError, match=match):
        decode_predictors(hand_stream(*steps), np.array([0, -1, -1, 1]), 2, path_graph(), chunk="SMAL", offset=0)


def test_cut_extended_and_flipped_streams_raise_only_format_errors():
    graph, labels, piece_count, (first, second, weights) = patch_window()
    stream = encode_predictors(first, second, weights, labels, piece_count, graph)
    with pytest.raises(CorruptDataError, match="bytes after the predictors"):
        decode_predictors(stream + b"\0", labels, piece_count, graph, chunk="SMAL", offset=0)
    with pytest.raises((TruncatedError, CorruptDataError)):
        decode_predictors(stream[:-3], labels, piece_count, graph, chunk="SMAL", offset=0)
    rng = np.random.default_rng(0)
    for _ in range(200):
        damaged = bytearray(stream)
        damaged[rng.integers(len(damaged))] ^= 1 << int(rng.integers(8))
        try:
            stored = decode_predictors(bytes(damaged), labels, piece_count, graph, chunk="SMAL", offset=0)
        except RtbFormatError:
            continue
        SmallTable.checked_predictors(stored, piece_count, 0)  # what decodes keeps the rules or is refused here


@pytest.mark.slow
def test_the_encoder_writes_coding_3_where_it_is_smaller_and_every_reader_decodes_it(tmp_path):
    """8 frames: the predictors are a large share of the small table, so coding 3 saves more than
    the 2% the encoder asks of it (with 24 frames it saves less, and coding 2 is kept)."""
    animation = bending_grid(41, 8)
    data = rtcodec.encode(animation, tol=0.002)
    windows = rtcodec.inspect(data)["windows"]
    assert [w["small_coding"] for w in windows] == [SMALL_CODING_GRAPH] and windows[0]["small_vertices"] > 100
    longer = rtcodec.inspect(rtcodec.encode(bending_grid(41, 24), tol=0.002))["windows"]
    assert [w["small_coding"] for w in longer] == [SMALL_CODING_SECTIONS]
    decoded = rtcodec.decode(data, smooth=False).vertices
    assert metrics.max_error(animation.vertices, decoded) <= 0.002
    path = tmp_path / "skin.rtb"
    path.write_bytes(data)
    with rtcodec.open(path) as reader:
        np.testing.assert_array_equal(reader.frame(5), decoded[5])
    decoder = rtcodec.Decoder(smooth=False)
    frames = []
    for i in range(0, len(data), 997):
        decoder.feed(data[i : i + 997])
        frames.extend(decoder)
    decoder.close()
    np.testing.assert_array_equal(np.stack(frames), decoded)
