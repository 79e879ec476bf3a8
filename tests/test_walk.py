"""The walks of spec/base-mesh.md 9.2 and 9.3 (vertex and face orders): round trips, their size on walk-like
orders, bad streams."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rtcodec.errors import CorruptDataError, RtcodecError, TruncatedError
from rtcodec.format.intcode import zigzag
from rtcodec.mesh.packing import pack_best
from rtcodec.mesh.rangecoder import RangeEncoder
from rtcodec.mesh.walk import (
    BACK_COUNT,
    JUMP,
    WALK_VERSIONS,
    _Models,
    _State,
    decode_walk,
    encode_walk,
    face_neighbours,
    vertex_neighbours,
)

SPHERE = trimesh.creation.icosphere(subdivisions=3)
FACES = np.asarray(SPHERE.faces, np.int64)
N = len(SPHERE.vertices)


def _breadth_first(faces, n, seed=0):
    """A walk-like vertex order: breadth first from random roots, neighbours in random order."""
    return _breadth_first_over(vertex_neighbours(faces, n), n, seed)


def _round_trip(sequence, faces, n, version=2):
    lists = vertex_neighbours(faces, n)
    data = encode_walk(sequence, lists, version=version)
    np.testing.assert_array_equal(decode_walk(data, lists, n, field="walk", offset=0, version=version), sequence)
    return data


def test_neighbour_lists_are_sorted_distinct_and_skip_the_vertex_itself():
    start, neighbours = vertex_neighbours(np.array([[0, 1, 2], [2, 1, 3], [3, 3, 0]]), 5)
    lists = [list(neighbours[start[v] : start[v + 1]]) for v in range(5)]
    assert lists == [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2], []]
    # ids of 2**16 and more take 64-bit pair keys
    start, neighbours = vertex_neighbours(np.array([[0, 69_999, 65_536]]), 70_000)
    assert [list(neighbours[start[v] : start[v + 1]]) for v in (0, 65_536, 69_999, 1)] == [
        [65_536, 69_999],
        [0, 69_999],
        [0, 65_536],
        [],
    ]


def test_face_neighbours_link_faces_along_each_edge_in_a_chain():
    # faces 0-3 share edge (0, 1); face 4 shares edge (1, 2) with face 0; face 5 touches no edge
    faces = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4], [1, 0, 5], [2, 1, 6], [7, 8, 9]])
    start, neighbours = face_neighbours(faces)
    lists = [list(neighbours[start[f] : start[f + 1]]) for f in range(6)]
    assert lists == [[1, 4], [0, 2], [1, 3], [2], [0], []]
    assert [list(part) for part in face_neighbours(np.zeros((0, 3), np.int64))] == [[0], []]
    # spec 9.2: corner pairs with equal ends count ({3, 3} links faces 0 and 1), and a face holding
    # a pair twice (face 2: {5, 6} from (5, 6) and (6, 5)) is linked past itself, not to itself
    start, neighbours = face_neighbours(np.array([[1, 3, 3], [4, 3, 3], [5, 6, 5], [6, 5, 7]]))
    assert [list(neighbours[start[f] : start[f + 1]]) for f in range(4)] == [[1], [0], [3], [2]]


@pytest.mark.parametrize("version", WALK_VERSIONS)
def test_walk_orders_cost_far_less_than_ranks_and_random_orders_round_trip(version):
    walk = _breadth_first(FACES, N)
    walk_size = len(_round_trip(walk, FACES, N, version))
    ranks_size = len(pack_best(zigzag(np.diff(np.argsort(walk), prepend=-1) - 1)))
    assert walk_size < 0.6 * ranks_size
    _round_trip(np.random.default_rng(3).permutation(N), FACES, N, version)
    _round_trip(np.arange(N), FACES, N, version)


@settings(max_examples=25)
@given(st.integers(1, 40), st.integers(0, 2**32 - 1), st.sampled_from(WALK_VERSIONS))
def test_any_permutation_round_trips_on_any_faces(n, seed, version):
    rng = np.random.default_rng(seed)
    faces = rng.integers(0, n, size=(rng.integers(0, 3 * n + 1), 3))
    _round_trip(rng.permutation(n), faces, n, version)


def _stream(symbols, version):
    """A walk stream from ``(model, arguments, symbol)`` steps, coded with fresh models of ``version``:
    ``model`` is ``hit``, ``back`` or ``index`` (``_Models``' accessor) or ``jump`` (its list)."""
    models, enc = _Models(version), RangeEncoder()
    for name, arguments, symbol in symbols:
        if name == "jump":
            enc.encode_small_uint(models.jump[arguments], symbol)
        else:
            enc.encode(getattr(models, f"{name}_model")(*arguments), symbol)
    return enc.finish()


@pytest.mark.parametrize(
    "version, symbols, message",
    [
        (1, [("back", (JUMP,), 0)], "steps back before the first item"),
        (2, [("back", (JUMP,), 0)], "steps back before the first item"),
        (1, [("back", (JUMP,), BACK_COUNT), ("jump", 0, 2 * 5000)], "jumps outside the mesh"),
        (2, [("back", (JUMP,), BACK_COUNT), ("jump", 0, 2 * N)], f"jumps to rank {N} of the {N} items not placed"),
        (2, [("back", (JUMP,), BACK_COUNT), ("jump", 0, 1)], f"jumps to rank -1 of the {N} items not placed"),
        # vertex 0, then a miss among its open neighbours and a jump of 0: back to vertex 0
        (
            1,
            [
                ("back", (JUMP,), BACK_COUNT),
                ("jump", 0, 0),
                ("hit", (JUMP, 3), 0),
                ("back", (JUMP,), BACK_COUNT),
                ("jump", 0, 0),
            ],
            "to a placed item",
        ),
    ],
)
def test_bad_walks_are_corrupt_data(version, symbols, message):
    with pytest.raises(CorruptDataError, match=message):
        decode_walk(
            _stream(symbols, version), vertex_neighbours(FACES, N), N, field="order.vertices", offset=0, version=version
        )


@pytest.mark.parametrize("version", WALK_VERSIONS)
def test_a_back_step_to_an_item_without_open_neighbours_is_corrupt_data(version):
    # three items without neighbours: jumps to items 0 and 1 (version 1: a step of +1 in id; version 2:
    # rank 0 of the items left), then a back step to item 0 (k = 2), whose open list is empty
    second_jump = 2 if version == 1 else 0
    symbols = [
        ("back", (JUMP,), BACK_COUNT),
        ("jump", 0, 0),
        ("back", (JUMP,), BACK_COUNT),
        ("jump", 0, second_jump),
        ("back", (JUMP,), 0),
    ]
    with pytest.raises(CorruptDataError, match="without open neighbours"):
        decode_walk(
            _stream(symbols, version),
            vertex_neighbours(np.zeros((0, 3), np.int64), 3),
            3,
            field="walk",
            offset=0,
            version=version,
        )


def test_version_2_jumps_step_in_rank_among_the_items_not_placed():
    # spec 9.3 by hand: five items without neighbours, so every item is a back symbol 32 and a jump;
    # rank deltas +2, -1, +1, -2, 0 from the rank of the item before (0 before the first)
    deltas = [2, -1, 1, -2, 0]
    symbols, jump_context = [], 0
    for delta in deltas:
        z = 2 * delta if delta >= 0 else -2 * delta - 1
        symbols += [("back", (JUMP,), BACK_COUNT), ("jump", jump_context, z)]
        jump_context = z.bit_length()
    data = _stream(symbols, 2)
    lists = vertex_neighbours(np.zeros((0, 3), np.int64), 5)
    # not placed before each step: 01234 -> 2; 0134 (2 had rank 2) -> 1; 034 (1 had 1) -> 4; 03 (4 had 2) -> 0; 3
    np.testing.assert_array_equal(decode_walk(data, lists, 5, field="walk", offset=0, version=2), [2, 1, 4, 0, 3])
    assert encode_walk(np.array([2, 1, 4, 0, 3]), lists, version=2) == data
    # version 1 reads the same stream as steps in id: 2, 1, 2 (placed)
    with pytest.raises(CorruptDataError, match="to a placed item"):
        decode_walk(_stream(symbols, 1), lists, 5, field="walk", offset=0, version=1)


def test_version_2_lists_open_neighbours_most_recently_touched_first():
    # a fan around vertex 0: 1-2-3-4-5 on its rim
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5]])
    state = _State(vertex_neighbours(faces, 6), 6, 2)
    state.place(0, 0)
    state.place(3, 1)
    # open(0): 1, 2, 4, 5 not placed; 2 and 4 were touched by 3 (position 1), 1 and 5 only by 0 itself
    assert state.open(0) == [2, 4, 1, 5]
    # open(3): 2 and 4, both touched by 0 (position 0), not counting 3 itself: ties by id
    assert state.open(3) == [2, 4]
    state.place(5, 2)
    assert state.open(0) == [4, 2, 1]
    assert _State(vertex_neighbours(faces, 6), 6, 1).open(0) == [1, 2, 3, 4, 5]  # version 1: by id


def test_version_2_walks_are_smaller_on_walk_like_orders():
    vertex_lists, face_lists = vertex_neighbours(FACES, N), face_neighbours(FACES)
    for lists, count in ((vertex_lists, N), (face_lists, len(FACES))):
        walk = _depth_first_over(lists, count, seed=4)
        sizes = [len(encode_walk(walk, lists, version=version)) for version in WALK_VERSIONS]
        assert sizes[1] < sizes[0]


@pytest.mark.parametrize("version", WALK_VERSIONS)
def test_unread_bytes_and_cut_streams_are_errors(version):
    lists = vertex_neighbours(FACES, N)
    data = encode_walk(_breadth_first(FACES, N), lists, version=version)
    with pytest.raises(CorruptDataError, match="unread bytes"):
        decode_walk(data + b"\0\0\0\0\0", lists, N, field="walk", offset=0, version=version)
    with pytest.raises((TruncatedError, CorruptDataError)):
        decode_walk(data[: len(data) // 2], lists, N, field="walk", offset=0, version=version)


@pytest.mark.parametrize("version", WALK_VERSIONS)
def test_flipped_bytes_raise_only_rtcodec_errors(version):
    lists = vertex_neighbours(FACES, N)
    data = bytearray(encode_walk(_breadth_first(FACES, N, seed=1), lists, version=version))
    rng = np.random.default_rng(0)
    for _ in range(200):
        mutated = bytearray(data)
        mutated[rng.integers(len(mutated))] ^= 1 << int(rng.integers(8))
        try:
            order = decode_walk(bytes(mutated), lists, N, field="walk", offset=0, version=version)
        except RtcodecError:
            continue
        assert sorted(order.tolist()) == list(range(N))  # what decodes is still an order of the N items


@pytest.mark.parametrize("version", WALK_VERSIONS)
def test_face_orders_along_the_surface_cost_less_than_deltas_and_round_trip(version):
    lists = face_neighbours(FACES)
    walk = _depth_first_over(lists, len(FACES))
    data = encode_walk(walk, lists, version=version)
    np.testing.assert_array_equal(
        decode_walk(data, lists, len(FACES), field="order.faces", offset=0, version=version), walk
    )
    deltas = pack_best(zigzag(np.diff(walk, prepend=-1) - 1))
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
            for w in rng.permutation(neighbours[start[v] : start[v + 1]]):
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
            stack.extend(int(w) for w in rng.permutation(neighbours[start[v] : start[v + 1]]) if not seen[w])
    return np.asarray(order)


def test_unknown_walk_versions_are_invalid_arguments():
    from rtcodec.errors import InvalidArgumentError

    lists = vertex_neighbours(FACES, N)
    with pytest.raises(InvalidArgumentError, match="walk version"):
        encode_walk(np.arange(N), lists, version=3)
    with pytest.raises(InvalidArgumentError, match="walk version"):
        decode_walk(b"", lists, N, field="walk", offset=0, version=0)


def _golden_mesh():
    """An icosphere, a fan of 40 faces round a hub vertex (open lists longer than 16) and two
    degenerate faces sharing the pair {3, 3}."""
    sphere = trimesh.creation.icosphere(subdivisions=2)
    n = len(sphere.vertices)
    rim = np.arange(40) + n + 1
    hub = np.stack([np.full(40, n), rim, np.roll(rim, -1)], axis=1)
    return np.concatenate([np.asarray(sphere.faces, np.int64), hub, [[3, 3, 5], [5, 3, 3]]]), n + 41


# (items, order, version): (bytes, sha256 prefix) of encode_walk's stream. Each stream was decoded
# to its sequence by an independent decoder written from spec/base-mesh.md 9.2 and 9.3 alone.
GOLDEN_WALKS = {
    ("vertices", "dfs", 1): (59, "7e2902925d462338"),
    ("vertices", "dfs", 2): (57, "977fbe7c80edfb59"),
    ("vertices", "bfs", 1): (150, "672040327388f580"),
    ("vertices", "bfs", 2): (136, "88bae3ba64efc743"),
    ("vertices", "random", 1): (261, "096accc4d466e9d4"),
    ("vertices", "random", 2): (256, "91afe20336abe833"),
    ("faces", "dfs", 1): (69, "b29dc7f377c5d0ff"),
    ("faces", "dfs", 2): (61, "b543b93d74081342"),
    ("faces", "bfs", 1): (232, "c50089d423d7795f"),
    ("faces", "bfs", 2): (231, "e70e28a24fcb5369"),
    ("faces", "random", 1): (466, "7b4daf346649af1d"),
    ("faces", "random", 2): (444, "47f58ca9d2f243f6"),
}


@pytest.mark.parametrize("key", sorted(GOLDEN_WALKS), ids=lambda key: "-".join(map(str, key)))
def test_walk_streams_are_the_golden_bytes(key):
    import hashlib

    items, order, version = key
    faces, vertex_count = _golden_mesh()
    lists = vertex_neighbours(faces, vertex_count) if items == "vertices" else face_neighbours(faces)
    count = vertex_count if items == "vertices" else len(faces)
    sequence = {
        "dfs": lambda: _depth_first_over(lists, count, seed=5),
        "bfs": lambda: _breadth_first_over(lists, count, seed=6),
        "random": lambda: np.random.default_rng(8).permutation(count),
    }[order]()
    data = encode_walk(sequence, lists, version=version)
    assert (len(data), hashlib.sha256(data).hexdigest()[:16]) == GOLDEN_WALKS[key]
    np.testing.assert_array_equal(decode_walk(data, lists, count, field="walk", offset=0, version=version), sequence)


def test_nearest_jumps_follow_the_spec_example():
    # spec 9.4's example: four items without neighbours at x = 0, 3, 1, 1; jumps z = 0, 1, 1, 0 from
    # anchors 0 (before the first item), 0, 3 and 1 give 0, 3 (d ties with 2, broken by id), 1, 2
    points = np.array([[0.0, 0, 0], [3, 0, 0], [1, 0, 0], [1, 0, 0]])
    symbols, jump_context = [], 0
    for z in (0, 1, 1, 0):
        symbols += [("back", (JUMP,), BACK_COUNT), ("jump", jump_context, z)]
        jump_context = z.bit_length()
    data = _stream(symbols, 2)
    lists = vertex_neighbours(np.zeros((0, 3), np.int64), 4)
    np.testing.assert_array_equal(
        decode_walk(data, lists, 4, field="walk", offset=0, version=2, points=points), [0, 3, 1, 2]
    )
    assert encode_walk(np.array([0, 3, 1, 2]), lists, version=2, points=points) == data


def _grid(side):
    """A side x side grid of squares, two triangles each; vertex ids scrambled, so that rank jumps
    between rows cost what they would in a coder's order."""
    ij = np.arange((side + 1) ** 2).reshape(side + 1, side + 1)
    quads = np.stack([ij[:-1, :-1].ravel(), ij[:-1, 1:].ravel(), ij[1:, 1:].ravel(), ij[1:, :-1].ravel()], axis=1)
    faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    scramble = np.random.default_rng(2).permutation(ij.size)
    points = np.stack(np.meshgrid(np.arange(side + 1.0), np.arange(side + 1.0), [0.0], indexing="ij"), -1).reshape(
        -1, 3
    )
    points_scrambled = np.empty_like(points)
    points_scrambled[scramble] = points
    return scramble[faces], points_scrambled, scramble[ij]


def test_nearest_jumps_cost_less_where_an_order_restarts_near_where_it_left_off():
    # separate squares (each its own four vertices, as at UV seams) on a 20 x 20 grid, listed row by
    # row: every square starts with a jump to a vertex next to the square before
    corners = np.array([[0.0, 0, 0], [0.9, 0, 0], [0.9, 0.9, 0], [0, 0.9, 0]])
    squares = np.array([[i, j, 0] for i in range(20) for j in range(20)], np.float64)
    points = (squares[:, None, :] + corners[None]).reshape(-1, 3)
    quad = np.arange(len(points)).reshape(-1, 4)
    faces = np.concatenate([quad[:, [0, 1, 2]], quad[:, [0, 2, 3]]])
    scramble = np.random.default_rng(3).permutation(len(points))  # canonical id of each vertex
    faces, canonical_points = scramble[faces], np.empty_like(points)
    canonical_points[scramble] = points
    order, points = scramble, canonical_points
    lists = vertex_neighbours(faces, len(points))
    ranked = encode_walk(order, lists, version=2)
    nearest = encode_walk(order, lists, version=2, points=points)
    np.testing.assert_array_equal(
        decode_walk(nearest, lists, len(points), field="walk", offset=0, version=2, points=points), order
    )
    assert len(nearest) < 0.8 * len(ranked)


@pytest.fixture(params=["scan", "tree"])
def nearest_search(request, monkeypatch):
    """Either search of ``_Nearest``: every unplaced item scanned, or a k-d tree rebuilt often."""
    from rtcodec.mesh import walk

    if request.param == "tree":
        monkeypatch.setattr(walk._Nearest, "SCAN_COUNT", 0)
        monkeypatch.setattr(walk._Nearest, "SCAN_SHARE", 1)  # the tree for every index but the last
        monkeypatch.setattr(walk._Nearest, "REBUILD_COUNT", 3)
    return request.param


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)  # the patch holds for every example
@given(st.integers(1, 60), st.integers(0, 2**32 - 1), st.sampled_from([1.0, 1e-3, 1e200, 0.0]))
def test_any_permutation_round_trips_with_nearest_jumps(nearest_search, n, seed, scale):
    # few distinct points (many ties in d), huge ones (d overflows to inf) and all points equal
    rng = np.random.default_rng(seed)
    faces = rng.integers(0, n, size=(rng.integers(0, 2 * n + 1), 3))
    points = rng.integers(-3, 4, size=(n, 3)) * scale
    sequence = rng.permutation(n)
    lists = vertex_neighbours(faces, n)
    data = encode_walk(sequence, lists, version=2, points=points)
    np.testing.assert_array_equal(
        decode_walk(data, lists, n, field="walk", offset=0, version=2, points=points), sequence
    )


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 400), st.integers(0, 2**32 - 1))
def test_a_jump_target_is_the_index_th_by_distance_then_id_sorted_or_partitioned(count, seed):
    from rtcodec.mesh import walk

    rng = np.random.default_rng(seed)
    d = rng.integers(0, 4, size=count).astype(np.float64)  # many ties: the id decides
    ids = rng.permutation(3 * count)[:count]
    index = int(rng.integers(0, count))
    expected = sorted(zip(d.tolist(), ids.tolist(), strict=False))[index][1]
    assert (
        walk._select_by_distance_then_id(ids, d, index) == expected
    )  # sorted up to _SORT_COUNT (128), else partitioned


def test_nearest_jumps_search_the_same_either_way(monkeypatch):
    # the tree's candidates decide nothing: the scan and the tree give the same stream and sequence
    from rtcodec.mesh import walk

    faces, points, ids = _grid(40)
    lists = vertex_neighbours(faces, len(points))
    order = _breadth_first_over(lists, len(points), seed=9)
    scanned = encode_walk(order, lists, version=2, points=points)
    monkeypatch.setattr(walk._Nearest, "SCAN_COUNT", 0)
    monkeypatch.setattr(walk._Nearest, "SCAN_SHARE", 1)
    monkeypatch.setattr(walk._Nearest, "REBUILD_COUNT", 5)
    assert encode_walk(order, lists, version=2, points=points) == scanned
    np.testing.assert_array_equal(
        decode_walk(scanned, lists, len(points), field="walk", offset=0, version=2, points=points), order
    )


def test_a_nearest_jump_past_the_items_left_is_corrupt_data():
    data = _stream([("back", (JUMP,), BACK_COUNT), ("jump", 0, 3)], 2)
    with pytest.raises(CorruptDataError, match="jumps to nearest 3 of the 3 items not placed"):
        decode_walk(
            data,
            vertex_neighbours(np.zeros((0, 3), np.int64), 3),
            3,
            field="walk",
            offset=0,
            version=2,
            points=np.zeros((3, 3)),
        )


def test_nearest_points_must_match_the_items_and_version_2():
    from rtcodec.errors import InvalidArgumentError

    lists = vertex_neighbours(FACES, N)
    with pytest.raises(InvalidArgumentError, match="nearest-jump points"):
        encode_walk(np.arange(N), lists, version=2, points=np.zeros((N - 1, 3)))
    with pytest.raises(InvalidArgumentError, match="nearest-jump points"):
        decode_walk(b"", lists, N, field="walk", offset=0, version=1, points=np.zeros((N, 3)))


def test_walks_coded_in_one_pass_are_those_coded_one_at_a_time():
    from rtcodec.mesh.walk import encode_walks

    faces, points, _ = _grid(12)
    lists = vertex_neighbours(faces, len(points))
    order = np.random.default_rng(6).permutation(len(points))
    assert encode_walks(order, lists, 2, [None, points, None]) == [
        encode_walk(order, lists, version=2),
        encode_walk(order, lists, version=2, points=points),
        encode_walk(order, lists, version=2),
    ]


def test_the_encoder_spends_the_search_budget_exactly_as_the_decoder_does(monkeypatch):
    # a crafted stream could make every nearest jump search every item, so decoding one has a budget;
    # the encoder counts what the decoder will spend and keeps rank jumps for a walk past it
    from rtcodec.errors import LimitExceededError
    from rtcodec.mesh import walk
    from rtcodec.mesh.walk import encode_walks

    faces, points, _ = _grid(30)
    lists = vertex_neighbours(faces, len(points))
    order = np.random.default_rng(7).permutation(len(points))
    searches = []
    original_init = walk._Nearest.__init__

    def recording_init(self, item_points):
        original_init(self, item_points)
        searches.append(self)

    monkeypatch.setattr(walk._Nearest, "__init__", recording_init)
    monkeypatch.setattr(walk._Nearest, "SCAN_COUNT", 64)  # the tree's ball searches too
    monkeypatch.setattr(walk._Nearest, "SCAN_SHARE", 8)
    monkeypatch.setattr(walk._Nearest, "needs_counting", lambda self: True)
    data = encode_walk(order, lists, version=2, points=points)
    decode_walk(data, lists, len(points), field="walk", offset=0, version=2, points=points)
    spent = searches[-1].examined
    assert spent > len(points) and searches[0].examined == spent  # the encoder's own count
    monkeypatch.setattr(walk._Nearest, "BUDGET_PER_ITEM", 0)
    monkeypatch.setattr(walk._Nearest, "BUDGET_BASE", spent)
    assert encode_walks(order, lists, 2, [points]) == [data]
    monkeypatch.setattr(walk._Nearest, "BUDGET_BASE", spent - 1)
    assert encode_walks(order, lists, 2, [None, points]) == [encode_walk(order, lists, version=2), None]
    with pytest.raises(LimitExceededError, match="nearest-jump searches"):
        decode_walk(data, lists, len(points), field="walk", offset=0, version=2, points=points)
    with pytest.raises(LimitExceededError, match="nearest-jump searches"):
        encode_walk(order, lists, version=2, points=points)
