"""Malformed base-mesh payloads raise only rtcodec errors, quickly; the range coder round-trips."""

from __future__ import annotations

import random
import struct
import time

import numpy as np
import pytest
import trimesh
from hypothesis import given
from hypothesis import strategies as st
from synthetic import seamed_sphere

from rtcodec.errors import (
    CorruptDataError,
    LimitExceededError,
    RtcodecError,
    TruncatedError,
)
from rtcodec.mesh import decode_base_mesh, encode_base_mesh
from rtcodec.mesh.codec import HEADER_SIZE, EncodedBaseMesh
from rtcodec.mesh.rangecoder import (
    AdaptiveModel,
    RangeDecoder,
    RangeEncoder,
    small_uint_model,
    uint_model,
)

LIMITS = {"max_vertex_count": 10**6, "max_face_count": 10**6}
SECONDS_PER_DECODE = 2.0


def _encoded():
    torus = trimesh.creation.torus(1.0, 0.3, major_sections=10, minor_sections=7)
    faces = torus.faces[np.random.default_rng(0).random(len(torus.faces)) > 0.15]
    sphere = trimesh.creation.icosphere(subdivisions=1)
    soup_vertices = sphere.vertices[sphere.faces.ravel()]
    soup_faces = np.arange(len(soup_vertices)).reshape(-1, 3)
    extra = np.concatenate([faces, faces[:3], [[0, 0, 1]]])
    return [
        encode_base_mesh(torus.vertices, extra, step=0.01, order="input"),
        encode_base_mesh(torus.vertices, faces, step=None, order="canonical"),
        encode_base_mesh(soup_vertices, soup_faces, step=0.01, order="input"),
        encode_base_mesh(*seamed_sphere(subdivisions=1), step=0.01, order="vertices"),
        encode_base_mesh(torus.vertices, extra, step=0.01, order="vertices"),
        _walk_encoded(),
        _face_walk_encoded(),
        _nearest_encoded(),
    ]


def _nearest_encoded() -> EncodedBaseMesh:
    """Base-mesh version 4: separate squares whose vertex walk jumps by distance (spec 9.4)."""
    from rtcodec.mesh.codec import FLAG_NEAREST_VERTEX_JUMPS

    corners = np.array([[0.0, 0, 0], [0.9, 0, 0], [0.9, 0.9, 0], [0, 0.9, 0]])
    vertices = (np.array([[x, y, 0.0] for y in range(5) for x in range(5)])[:, None] + corners).reshape(-1, 3)
    quads = np.arange(len(vertices)).reshape(-1, 4)
    pairs = np.stack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=1)
    faces = pairs[np.random.default_rng(2).permutation(len(pairs))].reshape(-1, 3)
    encoded = encode_base_mesh(vertices, faces, step=0.01, order="vertices")
    assert encoded.payload[0] == 4 and encoded.payload[1] & FLAG_NEAREST_VERTEX_JUMPS
    return encoded


def _face_walk_encoded() -> EncodedBaseMesh:
    """order='input' on a sphere whose faces come in a depth-first order: a walk-coded face part."""
    from rtcodec.mesh.codec import FLAG_FACE_WALK

    sphere = trimesh.creation.icosphere(subdivisions=2)
    order = np.asarray(trimesh.graph.traversals(sphere.face_adjacency, mode="dfs")[0])
    encoded = encode_base_mesh(sphere.vertices, sphere.faces[order], step=0.01, order="input")
    assert encoded.payload[1] & FLAG_FACE_WALK
    return encoded


def _walk_encoded() -> EncodedBaseMesh:
    """order='vertices' on a sphere numbered along a walk and its faces shuffled: a walk-coded vertex part."""
    from rtcodec.mesh.codec import _ORDER_HEADER, VERTEX_CODING_WALK

    sphere = trimesh.creation.icosphere(subdivisions=2)
    order = np.asarray(trimesh.graph.traversals(sphere.edges_unique, mode="bfs")[0])
    rank = np.empty(len(order), np.int64)
    rank[order] = np.arange(len(order))
    faces = rank[sphere.faces][np.random.default_rng(2).permutation(len(sphere.faces))]
    encoded = encode_base_mesh(sphere.vertices[order], faces, step=0.01, order="vertices")
    face_size, _, _ = _ORDER_HEADER.unpack_from(encoded.payload, len(encoded.payload) - encoded.order_size)
    assert face_size == 0 and encoded.payload[len(encoded.payload) - encoded.order_size + 12] == VERTEX_CODING_WALK
    return encoded


ENCODED = _encoded()
PAYLOADS = [encoded.payload for encoded in ENCODED]


def _decode_bounded(data: bytes) -> None:
    """Decode in under SECONDS_PER_DECODE of CPU time (a hang fails, a loaded machine does not);
    what decodes is a mesh: float64 (N, 3) positions and int32 (F, 3) faces indexing them."""
    start = time.process_time()
    try:
        positions, faces = decode_base_mesh(data, **LIMITS)
    except RtcodecError:
        positions = faces = None
    assert time.process_time() - start < SECONDS_PER_DECODE
    if positions is not None:
        assert positions.dtype == np.float64 and positions.ndim == 2 and positions.shape[1] == 3
        assert faces.dtype == np.int32 and faces.ndim == 2 and faces.shape[1] == 3
        assert faces.size == 0 or 0 <= faces.min() <= faces.max() < len(positions)


def test_valid_payloads_decode():
    for encoded in ENCODED:
        positions, faces = decode_base_mesh(encoded.payload, **LIMITS)
        np.testing.assert_array_equal(positions, encoded.positions)
        np.testing.assert_array_equal(faces, encoded.faces)


def test_every_truncation_raises():
    for payload in PAYLOADS:
        for cut in range(len(payload)):
            with pytest.raises((TruncatedError, CorruptDataError)):
                decode_base_mesh(payload[:cut], **LIMITS)


def test_trailing_bytes_raise():
    with pytest.raises(CorruptDataError):
        decode_base_mesh(PAYLOADS[0] + b"\0", **LIMITS)


@pytest.mark.slow
def test_random_byte_flips_raise_only_rtcodec_errors():
    rng = random.Random(1234)
    for _ in range(400):
        data = bytearray(rng.choice(PAYLOADS))
        for _ in range(rng.randint(1, 3)):
            i = rng.randrange(len(data))
            data[i] = rng.randrange(256) if rng.random() < 0.5 else data[i] ^ (1 << rng.randrange(8))
        _decode_bounded(bytes(data))


@given(st.binary(min_size=0, max_size=200), st.integers(0, 2))
def test_arbitrary_bytes_after_a_valid_header_raise_only_rtcodec_errors(tail, which):
    payload = PAYLOADS[which]
    _decode_bounded(payload[:HEADER_SIZE] + tail)
    _decode_bounded(tail)


def _with_u32(payload: bytes, offset: int, value: int) -> bytes:
    return payload[:offset] + struct.pack("<I", value) + payload[offset + 4 :]


def test_absurd_counts_are_refused_before_allocation():
    payload = PAYLOADS[0]
    with pytest.raises(LimitExceededError, match="vertex_count"):
        decode_base_mesh(_with_u32(payload, 4, 2**32 - 1), **LIMITS)
    with pytest.raises(LimitExceededError, match="face_count"):
        decode_base_mesh(_with_u32(payload, 8, 2**32 - 1), **LIMITS)
    with pytest.raises(LimitExceededError):
        decode_base_mesh(payload, max_vertex_count=10, max_face_count=10**6)
    for offset in range(12, 36, 4):
        with pytest.raises(RtcodecError):
            decode_base_mesh(_with_u32(payload, offset, 2**31), **LIMITS)
    with pytest.raises(TruncatedError):
        decode_base_mesh(_with_u32(payload, 68, 2**31), **LIMITS)


def test_unknown_version_is_refused():
    with pytest.raises(RtcodecError, match="version"):
        decode_base_mesh(b"\x09" + PAYLOADS[0][1:], **LIMITS)


@given(
    st.lists(st.integers(0, 17), max_size=300),
    st.lists(st.integers(0, 2**40), max_size=50),
    st.lists(st.integers(0, 5000), max_size=50),
)
def test_range_coder_round_trips(symbols, big, small):
    enc = RangeEncoder()
    model, buckets, smalls = AdaptiveModel(18), uint_model(), small_uint_model()
    for s in symbols:
        enc.encode(model, s)
    for v in big:
        enc.encode_uint(buckets, v)
    for v in small:
        enc.encode_small_uint(smalls, v)
    data = enc.finish()
    dec = RangeDecoder(data, field="test", offset=0)
    model, buckets, smalls = AdaptiveModel(18), uint_model(), small_uint_model()
    assert [dec.decode(model) for _ in symbols] == symbols
    assert [dec.decode_uint(buckets) for _ in big] == big
    assert [dec.decode_small_uint(smalls) for _ in small] == small
    assert dec.consumed_size == len(data)


def test_range_coder_skewed_stream_is_compact():
    enc = RangeEncoder()
    model = AdaptiveModel(4)
    for i in range(20000):
        enc.encode(model, 0 if i % 50 else 3)
    # Entropy of p=0.98 is ~0.14 bits/symbol: ~350 bytes; allow adaptation overhead.
    assert len(enc.finish()) < 600


@given(st.lists(st.integers(0, 2**64 - 1), max_size=60), st.integers(0, 1))
def test_integer_arrays_round_trip_in_both_modes(values, mode):
    from rtcodec.mesh.packing import _rc_pack, pack_zpacked, unpack_best

    array = np.asarray(values, dtype=np.uint64)
    data = (b"\x00" + pack_zpacked(array)) if mode == 0 or not values else (b"\x01" + _rc_pack(array))
    np.testing.assert_array_equal(unpack_best(data, len(values), field="t", offset=0), array)
    with pytest.raises((CorruptDataError, TruncatedError)):
        unpack_best(data + b"\x00", len(values), field="t", offset=0)
    with pytest.raises(CorruptDataError):
        unpack_best(b"\x07" + data[1:], len(values), field="t", offset=0)


def test_best_packing_picks_the_smaller_mode():
    from rtcodec.mesh.packing import pack_best

    rng = np.random.default_rng(3)
    noisy = rng.geometric(0.3, size=4000).astype(np.uint64)  # no repeats for zstd to find
    periodic = np.tile(np.arange(40, dtype=np.uint64) * 1000, 100)  # zstd finds the period
    assert pack_best(noisy)[0] == 1
    assert pack_best(periodic)[0] == 0
