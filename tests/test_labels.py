"""LABM: labels range-coded over the base mesh's graph (spec/rtb-v1.md 4.4.1, rtcodec.graph.labels)."""

from __future__ import annotations

import numpy as np
import pytest

import rtcodec
from rtcodec.errors import CorruptDataError, RtbFormatError, TruncatedError
from rtcodec.format.chunks import LabelRecord
from rtcodec.format.framing import chunk_crc32, parse_chunk, parse_chunk_header
from rtcodec.format.limits import DEFAULT_LIMITS
from rtcodec.graph.labels import LabelGraph, decode_labels, encode_labels
from rtcodec.stream.labels import label_chunk, read_label_chunk


def grid_mesh(side: int) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = np.meshgrid(np.arange(side, dtype=np.float64), np.arange(side, dtype=np.float64))
    positions = np.stack([xs.ravel(), ys.ravel(), np.zeros(side * side)], axis=1)
    faces = []
    for y in range(side - 1):
        for x in range(side - 1):
            i = y * side + x
            faces += [[i, i + 1, i + side + 1], [i, i + side + 1, i + side]]
    return positions, np.array(faces, dtype=np.int64)


def patch_labels(positions: np.ndarray, piece_count: int, seed: int) -> np.ndarray:
    """Stored labels of nearest-seed patches (0 = small for a few scattered vertices)."""
    rng = np.random.default_rng(seed)
    seeds = positions[rng.choice(len(positions), piece_count, replace=False)]
    stored = np.argmin(((positions[:, None] - seeds[None]) ** 2).sum(axis=2), axis=1) + 1
    stored[rng.random(len(positions)) < 0.05] = 0
    return stored


def spec_graph(positions: np.ndarray, faces: np.ndarray) -> tuple[list[int], list[list[int]]]:
    """The spec's order and, per vertex of it, the earlier neighbours, written from the text alone."""
    n = len(positions)
    neighbours = [set() for _ in range(n)]
    for face in faces.tolist():
        for a, b in ((face[0], face[1]), (face[1], face[2]), (face[2], face[0])):
            if a != b:
                neighbours[a].add(b)
                neighbours[b].add(a)
    groups: dict[bytes, list[int]] = {}
    for j in range(n):
        groups.setdefault(positions[j].tobytes(), []).append(j)
    for members in groups.values():
        for a, b in zip(members, members[1:], strict=False):
            neighbours[a].add(b)
            neighbours[b].add(a)
    visited, order = [False] * n, []
    for root in range(n):
        if visited[root]:
            continue
        visited[root] = True
        queue = [root]
        while queue:
            v = queue.pop(0)
            order.append(v)
            for u in sorted(neighbours[v]):
                if not visited[u]:
                    visited[u] = True
                    queue.append(u)
    position = {v: i for i, v in enumerate(order)}
    return order, [sorted(u for u in neighbours[v] if position[u] < position[v]) for v in order]


def soup_with_twins(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Triangles that share vertices, triangles that share only positions (twins), a lone vertex,
    a degenerate face and a few components."""
    rng = np.random.default_rng(seed)
    positions, faces = grid_mesh(5)
    split = positions[faces[:6].ravel()]  # 6 faces again, each with its own 3 corners: twins of grid vertices
    lone = np.array([[9.0, 9.0, 9.0]])
    positions = np.concatenate([positions, split, lone, positions[:3] + 100.0])
    faces = np.concatenate([faces, 25 + np.arange(18).reshape(6, 3), [[44, 45, 46], [44, 44, 45]]])
    order = rng.permutation(len(positions))  # scramble the vertex numbering
    inverse = np.argsort(order)
    return positions[order], inverse[faces]


@pytest.mark.parametrize("seed", range(4))
def test_graph_follows_the_spec(seed):
    positions, faces = soup_with_twins(seed)
    graph = LabelGraph(positions, faces)
    order, prior = spec_graph(positions, faces)
    assert graph.order.tolist() == order
    assert [
        graph.prior_indices[graph.prior_offsets[i] : graph.prior_offsets[i + 1]].tolist() for i in range(len(order))
    ] == prior


def test_twins_are_bit_identical_positions_only():
    positions = np.array([[0.0, 0.0, 0.0], [-0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    graph = LabelGraph(positions, np.zeros((0, 3), dtype=np.int64))
    # 0 and 2 are twins; -0.0 differs from 0.0 by its bits, so 1 starts its own component
    assert graph.order.tolist() == [0, 2, 1, 3]


@pytest.mark.parametrize("piece_count", [0, 1, 3, 17, 300])
def test_round_trip(piece_count):
    positions, faces = grid_mesh(20)
    graph = LabelGraph(positions, faces)
    stored = (
        patch_labels(positions, piece_count, seed=piece_count)
        if piece_count
        else np.zeros(len(positions), dtype=np.int64)
    )
    data = encode_labels(stored, piece_count, graph)
    np.testing.assert_array_equal(decode_labels(data, piece_count, graph, chunk="LABM", offset=0), stored)


def test_round_trip_of_labels_that_ignore_the_mesh():
    """Random labels (and more than 16 raw bits each: P >= 2^16) still round-trip, by escapes."""
    positions, faces = grid_mesh(12)
    graph = LabelGraph(positions, faces)
    stored = np.random.default_rng(3).integers(0, 70_000, size=len(positions))
    data = encode_labels(stored, 70_000, graph)
    np.testing.assert_array_equal(decode_labels(data, 70_000, graph, chunk="LABM", offset=0), stored)


def test_patches_cost_only_their_boundaries():
    """1600 vertices in 12 patches: LABM pays about where patches meet, whatever the vertex order;
    LABL's zstd finds the rows of a row-major grid but not a scrambled order."""
    positions, faces = grid_mesh(40)
    stored = patch_labels(positions, 12, seed=1)
    stored[stored == 0] = 1
    scramble = np.random.default_rng(0).permutation(len(positions))
    inverse = np.argsort(scramble)
    sizes = {}
    for name, (p, f, s) in {
        "rows": (positions, faces, stored),
        "scrambled": (positions[scramble], inverse[faces], stored[scramble]),
    }.items():
        coded = len(encode_labels(s, 12, LabelGraph(p, f)))
        packed = len(label_chunk(LabelRecord(0, 1, (s - 1).astype(np.int32), 12), None, 19)) - 28 - 16
        sizes[name] = coded, packed
    assert all(coded < 0.12 * len(positions) for coded, _ in sizes.values())
    assert sizes["rows"][0] < sizes["rows"][1] and sizes["scrambled"][0] < sizes["scrambled"][1] / 3, sizes


def test_bad_streams_raise_format_errors():
    positions, faces = grid_mesh(6)
    graph = LabelGraph(positions, faces)
    stored = patch_labels(positions, 3, seed=2)
    data = encode_labels(stored, 3, graph)
    with pytest.raises(CorruptDataError, match="bytes after"):
        decode_labels(data + b"\x00", 3, graph, chunk="LABM", offset=0)
    with pytest.raises(TruncatedError):
        decode_labels(data[:3], 3, graph, chunk="LABM", offset=0)
    with pytest.raises(CorruptDataError, match="out of range"):
        decode_labels(
            encode_labels(np.full(len(positions), 3), 3, graph), 2, graph, chunk="LABM", offset=0
        )  # same raw width
    for position in range(len(data)):  # every flipped bit: a format error or other labels, never another exception
        for bit in range(8):
            damaged = bytearray(data)
            damaged[position] ^= 1 << bit
            try:
                labels = decode_labels(bytes(damaged), 3, graph, chunk="LABM", offset=0)
            except RtbFormatError:
                continue
            assert (
                labels.shape == (len(positions),) and 0 <= labels.min() and labels.max() <= 3
            )  # one label in 0..piece_count per vertex


def _hand_coded(steps) -> bytes:
    """A stream of ``("raw", value, bits)``, ``("run", value)``, ``("rank", model, rank)`` steps."""
    from rtcodec.graph.labels import RANK_MODEL_COUNT, RANK_SYMBOL_COUNT
    from rtcodec.mesh.rangecoder import AdaptiveModel, RangeEncoder, uint_model

    encoder = RangeEncoder()
    run_model, models = uint_model(), [AdaptiveModel(RANK_SYMBOL_COUNT) for _ in range(RANK_MODEL_COUNT)]
    for step in steps:
        if step[0] == "raw":
            encoder.encode_bits(step[1], step[2])
        elif step[0] == "run":
            encoder.encode_uint(run_model, step[1])
        else:
            encoder.encode(models[step[1]], step[2])
    return encoder.finish()


TRIANGLE = LabelGraph(np.array([[0.0, 0, 0], [1.0, 0, 0], [0.0, 1, 0]]), np.array([[0, 1, 2]]))


def test_hand_coded_stream_decodes_as_the_spec_says():
    """One triangle, P = 2: vertex 0 raw 1; vertex 1 (neighbour labels {1}) a run of 0, so raw 2;
    vertex 2 (neighbours' labels {1, 2}, a tie: rank model 1) rank 1, the larger label."""
    data = _hand_coded([("raw", 1, 2), ("run", 0), ("raw", 2, 2), ("rank", 1, 1)])
    assert decode_labels(data, 2, TRIANGLE, chunk="LABM", offset=0).tolist() == [1, 2, 2]
    data = _hand_coded([("raw", 1, 2), ("run", 2)])  # a run of two: both take label 1
    assert decode_labels(data, 2, TRIANGLE, chunk="LABM", offset=0).tolist() == [1, 1, 1]


def test_rank_past_the_neighbours_labels_is_corrupt():
    """Vertex 2's coded neighbours hold two labels, so rank 2 is invalid."""
    data = _hand_coded([("raw", 1, 2), ("run", 0), ("raw", 2, 2), ("rank", 1, 2)])
    with pytest.raises(CorruptDataError, match="rank"):
        decode_labels(data, 2, TRIANGLE, chunk="LABM", offset=0)


def test_run_past_the_last_vertex_is_corrupt():
    data = _hand_coded([("raw", 1, 2), ("run", 5)])
    with pytest.raises(CorruptDataError, match="run of labels past"):
        decode_labels(data, 2, TRIANGLE, chunk="LABM", offset=0)


def test_writer_keeps_the_smaller_chunk_and_the_reader_takes_both():
    positions, faces = grid_mesh(20)
    graph = LabelGraph(positions, faces)
    stored = patch_labels(positions, 5, seed=4)
    record = LabelRecord(0, 10, (stored - 1).astype(np.int32), 5)
    packed = label_chunk(record, None, 19)
    chosen = label_chunk(record, graph, 19)
    assert packed[:4] == b"LABL" and chosen[:4] == b"LABM" and len(chosen) < len(packed)
    for chunk in (packed, chosen):
        back = read_label_chunk(parse_chunk(chunk), len(positions), DEFAULT_LIMITS, lambda: graph)
        np.testing.assert_array_equal(back.labels, record.labels)
        assert (back.first_frame, back.frame_count, back.piece_count) == (0, 10, 5)
    tiny = LabelRecord(0, 1, np.zeros(3, dtype=np.int32), 1)  # 3 vertices: LABM is no smaller, LABL stays
    tiny_graph = LabelGraph(positions[:3], np.array([[0, 1, 2]]))
    assert label_chunk(tiny, tiny_graph, 19)[:4] == b"LABL"


def test_labm_record_rules_are_labl_rules():
    """A LABM whose labels disagree with its head (small count, empty piece) is corrupt, as for LABL."""
    from rtcodec.format.chunks import LabelHead
    from rtcodec.format.constants import TAG_LABM
    from rtcodec.format.framing import build_chunk

    positions, faces = grid_mesh(4)
    graph = LabelGraph(positions, faces)
    stored = np.ones(16, dtype=np.int64)
    for head, message in ((LabelHead(0, 1, 1, 2), "small vertex count"), (LabelHead(0, 1, 2, 0), "no vertex")):
        chunk = build_chunk(
            TAG_LABM, head.to_payload() + encode_labels(stored, head.piece_count, graph), critical=True, zstd_level=None
        )
        with pytest.raises(CorruptDataError, match=message):
            read_label_chunk(parse_chunk(chunk), 16, DEFAULT_LIMITS, lambda: graph)


def test_encoder_graph_matches_the_decoders():
    """The encoder builds its graph from its own copy of the decoded base mesh: it must be the
    decoder's (bit-identical positions decide the twins)."""
    from rtcodec.samples import sample_animation
    from rtcodec.stream.decoder import Decoder

    animation = sample_animation(6, ring_count=6, side_count=5)
    for options in (
        {},
        {"order": "vertices"},
        {"order": "canonical"},
        {"options": rtcodec.EncoderOptions(mesh_codec="raw")},
    ):
        encoder = rtcodec.Encoder(animation.faces, animation.vertex_count, tol=0.01, **options)
        data = b"".join(encoder.push(frame) for frame in animation.vertices) + encoder.finish()
        decoder = Decoder()
        decoder.feed(data)
        assert decoder.read_info()
        ours, theirs = encoder.window_settings.label_graph, decoder.info.label_graph()
        assert (
            ours.order.tolist() == theirs.order.tolist()
            and ours.prior_indices.tolist() == theirs.prior_indices.tolist()
        ), options
        assert "LABM" in rtcodec.inspect(data)["bytes_per_tag"], options


def test_flipped_labm_payload_with_fixed_crc_raises_only_format_errors():
    """Bytes of a real LABM payload flipped and the CRC recomputed (past the checksum): decoding
    raises RtbFormatError or yields frames, nothing else."""
    from rtcodec.format.constants import CHUNK_HEADER_SIZE
    from rtcodec.samples import sample_animation

    data = rtcodec.encode(sample_animation(4, ring_count=5, side_count=4), tol=0.01)
    start = data.index(b"LABM")
    header = parse_chunk_header(data[start : start + CHUNK_HEADER_SIZE], start, DEFAULT_LIMITS)
    payload_start = start + header.header_size
    shape = rtcodec.decode(data).vertices.shape
    for position in range(payload_start + 16, payload_start + header.payload_size):
        damaged = bytearray(data)
        damaged[position] ^= 0x5A
        crc = chunk_crc32(
            bytes(damaged[start : start + 24]),
            bytes(damaged[start + CHUNK_HEADER_SIZE : payload_start]),
            bytes(damaged[payload_start : payload_start + header.payload_size]),
        )
        damaged[start + 24 : start + CHUNK_HEADER_SIZE] = crc.to_bytes(4, "little")
        try:
            decoded = rtcodec.decode(bytes(damaged))
        except RtbFormatError:
            continue
        assert decoded.vertices.shape == shape, position  # frame and vertex counts come from HEAD
