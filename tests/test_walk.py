"""The walk of spec/base-mesh.md 9.1 (vertex and face orders): round trips, its size on walk-like orders, bad streams."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from rtcodec.errors import CorruptDataError, RtcodecError, TruncatedError
from rtcodec.mesh.packing import pack_uints_best, zigzag
from rtcodec.mesh.rangecoder import RangeEncoder
from rtcodec.mesh.walk import BACK_COUNT, _Models, decode_walk, encode_walk, face_neighbours, vertex_neighbours

SPHERE = trimesh.creation.icosphere(subdivisions=3)
FACES = np.asarray(SPHERE.faces, np.int64)
N = len(SPHERE.vertices)


def _breadth_first(faces, n, seed=0):
    """A walk-like vertex order: breadth first from random roots, neighbours in random order."""
    return _breadth_first_over(vertex_neighbours(faces, n), n, seed)


def _round_trip(sequence, faces, n):
    lists = vertex_neighbours(faces, n)
    data = encode_walk(sequence, lists)
    np.testing.assert_array_equal(decode_walk(data, lists, n, field="walk", offset=0), sequence)
    return data


def test_neighbour_lists_are_sorted_distinct_and_skip_the_vertex_itself():
    start, neighbours = vertex_neighbours(np.array([[0, 1, 2], [2, 1, 3], [3, 3, 0]]), 5)
    lists = [neighbours[start[v]:start[v + 1]] for v in range(5)]
    assert lists == [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2], []]


def test_face_neighbours_link_faces_along_each_edge_in_a_chain():
    # faces 0-3 share edge (0, 1); face 4 shares edge (1, 2) with face 0; face 5 touches no edge
    faces = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4], [1, 0, 5], [2, 1, 6], [7, 8, 9]])
    start, neighbours = face_neighbours(faces)
    lists = [neighbours[start[f]:start[f + 1]] for f in range(6)]
    assert lists == [[1, 4], [0, 2], [1, 3], [2], [0], []]
    assert face_neighbours(np.zeros((0, 3), np.int64)) == ([0], [])


def test_walk_orders_cost_far_less_than_ranks_and_random_orders_round_trip():
    walk = _breadth_first(FACES, N)
    walk_size = len(_round_trip(walk, FACES, N))
    ranks_size = len(pack_uints_best(zigzag(np.diff(np.argsort(walk), prepend=-1) - 1)))
    assert walk_size < 0.6 * ranks_size
    _round_trip(np.random.default_rng(3).permutation(N), FACES, N)
    _round_trip(np.arange(N), FACES, N)


@settings(max_examples=25)
@given(st.integers(1, 40), st.integers(0, 2**32 - 1))
def test_any_permutation_round_trips_on_any_faces(n, seed):
    rng = np.random.default_rng(seed)
    faces = rng.integers(0, n, size=(rng.integers(0, 3 * n + 1), 3))
    _round_trip(rng.permutation(n), faces, n)


def _stream(symbols):
    """A walk stream from (model name, index, symbol) steps, coded with fresh models."""
    models, enc = _Models(), RangeEncoder()
    for name, index, symbol in symbols:
        model = getattr(models, name)
        model = model if index is None else model[index]
        if name == "jump":
            enc.encode_small_uint(model, symbol)
        else:
            enc.encode(model, symbol)
    return enc.finish()


@pytest.mark.parametrize("symbols, message", [
    ([("back", None, 0)], "steps back before the first item"),
    ([("back", None, BACK_COUNT), ("jump", 0, 2 * 5000)], "jumps outside the mesh"),
    # vertex 0, then a miss among its open neighbours and a jump of 0: back to vertex 0
    ([("back", None, BACK_COUNT), ("jump", 0, 0), ("hit", 2, 0), ("back", None, BACK_COUNT), ("jump", 0, 0)],
     "to a placed item"),
])
def test_bad_walks_are_corrupt_data(symbols, message):
    with pytest.raises(CorruptDataError, match=message):
        decode_walk(_stream(symbols), vertex_neighbours(FACES, N), N, field="order.vertices", offset=0)


def test_unread_bytes_and_cut_streams_are_errors():
    lists = vertex_neighbours(FACES, N)
    data = encode_walk(_breadth_first(FACES, N), lists)
    with pytest.raises(CorruptDataError, match="unread bytes"):
        decode_walk(data + b"\0\0\0\0\0", lists, N, field="walk", offset=0)
    with pytest.raises((TruncatedError, CorruptDataError)):
        decode_walk(data[: len(data) // 2], lists, N, field="walk", offset=0)


def test_flipped_bytes_raise_only_rtcodec_errors():
    lists = vertex_neighbours(FACES, N)
    data = bytearray(encode_walk(_breadth_first(FACES, N, seed=1), lists))
    rng = np.random.default_rng(0)
    for _ in range(200):
        mutated = bytearray(data)
        mutated[rng.integers(len(mutated))] ^= 1 << int(rng.integers(8))
        try:
            decode_walk(bytes(mutated), lists, N, field="walk", offset=0)
        except RtcodecError:
            pass


def test_face_orders_along_the_surface_cost_less_than_deltas_and_round_trip():
    lists = face_neighbours(FACES)
    walk = _depth_first_over(lists, len(FACES))
    data = encode_walk(walk, lists)
    np.testing.assert_array_equal(decode_walk(data, lists, len(FACES), field="order.faces", offset=0), walk)
    deltas = pack_uints_best(zigzag(np.diff(walk, prepend=-1) - 1))
    assert len(data) < 0.6 * len(deltas)


def _breadth_first_over(lists, count, seed=0):
    """Items in breadth-first order over ``lists`` from random roots, neighbours in random order."""
    start, neighbours = lists
    rng = np.random.default_rng(seed)
    seen, order = np.zeros(count, bool), []
    for root in rng.permutation(count):
        if seen[root]:
            continue
        seen[root] = True
        queue = [int(root)]
        while queue:
            v = queue.pop(0)
            order.append(v)
            for w in rng.permutation(neighbours[start[v]:start[v + 1]]):
                if not seen[w]:
                    seen[w] = True
                    queue.append(int(w))
    return np.asarray(order)


def _depth_first_over(lists, count, seed=0):
    """Items in depth-first order over ``lists`` (a strip-like walk), neighbours in random order."""
    start, neighbours = lists
    rng = np.random.default_rng(seed)
    seen, order = np.zeros(count, bool), []
    for root in rng.permutation(count):
        stack = [int(root)]
        while stack:
            v = stack.pop()
            if seen[v]:
                continue
            seen[v] = True
            order.append(v)
            stack.extend(int(w) for w in rng.permutation(neighbours[start[v]:start[v + 1]]) if not seen[w])
    return np.asarray(order)
