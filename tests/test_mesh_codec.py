"""Round trips of the base-mesh codec: shared meshes, generated triangulations, lossless mode."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from conftest import shared_path
from hypothesis import given
from hypothesis import strategies as st
from synthetic import seamed_sphere

from rtcodec.errors import CorruptDataError, InvalidArgumentError
from rtcodec.io.mesh_file import read_base_mesh
from rtcodec.mesh import ORDERS, decode_base_mesh, encode_base_mesh


def _normalised(faces: np.ndarray) -> np.ndarray:
    """Faces rotated to their lexicographically smallest rotation, rows sorted: equal iff the two
    lists hold the same oriented triangles."""
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    rots = np.stack([np.roll(faces, -k, axis=1) for k in range(3)], axis=1)  # (F, 3, 3)
    best = rots[:, 0]
    for k in (1, 2):
        cand = rots[:, k]
        less = [tuple(a) < tuple(b) for a, b in zip(cand.tolist(), best.tolist(), strict=False)]
        best = np.where(np.asarray(less, bool)[:, None], cand, best)
    return best[np.lexsort(best.T[::-1])]


def check_round_trip(vertices, faces, step, order):
    """Encode, decode, and check every promise of the contract; returns the encoding."""
    vertices = np.asarray(vertices)
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    order_mode = order
    enc = encode_base_mesh(vertices, faces, step=step, order=order_mode)
    positions, out_faces = decode_base_mesh(enc.payload, max_vertex_count=len(vertices), max_face_count=len(faces))
    assert positions.dtype == np.float64 and out_faces.dtype == np.int32
    np.testing.assert_array_equal(positions, enc.positions)
    np.testing.assert_array_equal(out_faces, enc.faces)
    order = enc.vertex_order
    assert sorted(order.tolist()) == list(range(len(vertices)))
    if order_mode == "input":
        np.testing.assert_array_equal(order, np.arange(len(vertices)))
        np.testing.assert_array_equal(out_faces, faces)
    else:
        if order_mode == "vertices":
            np.testing.assert_array_equal(order, np.arange(len(vertices)))
        np.testing.assert_array_equal(_normalised(order[out_faces]), _normalised(faces))
    source = vertices[order]
    if step is None:
        expected = source.astype(np.float32)
        np.testing.assert_array_equal(positions.astype(np.float32).view(np.uint32), expected.view(np.uint32))
    else:
        err = np.abs(positions - source.astype(np.float64)).max() if len(source) else 0.0
        assert err <= step / 2 * (1 + 1e-9) + 1e-12 * np.abs(source).max()
    return enc


def _load_static(path):
    """The project's own reader: OBJ by rtcodec's parser (polygons fan-triangulated), others by trimesh."""
    vertices, faces = read_base_mesh(path)
    return np.asarray(vertices, np.float64), np.asarray(faces, np.int64)


def _step(vertices, bits):
    extent = float(np.ptp(vertices, axis=0).max())
    return (extent if extent > 0 else 1.0) / (2**bits - 1)


STATIC_NAMES = [
    "draco-testdata/cube_att.obj",
    "draco-testdata/cube_quads.obj",
    "draco-testdata/deg_faces.obj",
    "draco-testdata/degenerate_mesh.obj",
    "draco-testdata/extra_vertex.obj",
    "draco-testdata/multiple_isolated_triangles.obj",
    "draco-testdata/multiple_tetrahedrons.obj",
    "draco-testdata/non_manifold_wrap.obj",
    "draco-testdata/octagon.obj",
    "draco-testdata/test_nm.obj",
    "draco-testdata/test_nm_trans.obj",
    "draco-testdata/three_faces_123.obj",
    "draco-testdata/two_faces_123.obj",
    "libigl/2triangles.off",
    "libigl/3holes.off",
    "libigl/beetle.off",
    "libigl/bumpy.off",
    "libigl/bunny.off",
    "libigl/camelhead.off",
    "libigl/cow.off",
    "libigl/decimated-knight.off",
    "libigl/fertility.off",
    "libigl/halftunnel.off",
    "libigl/horse_quad.obj",
    "libigl/lion.off",
    "libigl/planexy.off",
    "trimesh-models/7_8ths_cube.stl",
    "trimesh-models/featuretype.STL",
    "trimesh-models/fixed_top.ply",
    "trimesh-models/jacked.obj",
    "trimesh-models/joined_tetrahedra.obj",
    "trimesh-models/multibody.stl",
    "trimesh-models/not_convex.obj",
    "trimesh-models/plate_holes.STL",
    "trimesh-models/quadknot.obj",
    "trimesh-models/soup.stl",
    "trimesh-models/teapot.stl",
    "trimesh-models/tube.obj",
    "trimesh-models/two_objects.obj",
    "trimesh-models/wallhole.obj",
]


@pytest.mark.slow
@pytest.mark.parametrize("name", STATIC_NAMES)
def test_shared_static_mesh_round_trips(name):
    vertices, faces = _load_static(shared_path("static", *name.split("/")))
    check_round_trip(vertices, faces, _step(vertices, 11), "input")
    if len(vertices) <= 5000:  # the canonical order on the small ones (keeps the suite fast)
        check_round_trip(vertices, faces, _step(vertices, 8), "canonical")
        check_round_trip(vertices, faces, _step(vertices, 8), "vertices")


def test_static_list_covers_the_shared_folder():
    root = shared_path("static")
    found = sorted(str(p.relative_to(root)) for p in root.glob("*/*") if p.suffix.lower() not in (".txt", ".md"))
    assert found == sorted(STATIC_NAMES)


@pytest.mark.slow
def test_shared_animation_base_meshes_round_trip_lossless_and_quantised():
    for path in sorted(shared_path("anim").glob("*/*.npz")):
        with np.load(path) as npz:
            vertices, faces = npz["vertices"][0], npz["faces"]
        check_round_trip(vertices, faces, None, "input")
        check_round_trip(vertices, faces, _step(vertices, 14), "canonical")


@pytest.mark.slow
def test_shared_gltf_characters_with_uv_seams_round_trip():
    for name in ("fox/Fox.glb", "cesiumman/CesiumMan.glb"):
        scene = trimesh.load(shared_path("anim", *name.split("/")), process=False)
        for mesh in scene.dump():
            vertices = np.asarray(mesh.vertices)
            check_round_trip(vertices, mesh.faces, _step(vertices, 11), "input")


def test_manifold_primitives_cost_little_connectivity():
    sphere = trimesh.creation.icosphere(subdivisions=4)
    enc = check_round_trip(sphere.vertices, sphere.faces, 1e-3, "canonical")
    # Regular mesh: almost every valence is 6; the whole connectivity is a few dozen bytes.
    assert enc.connectivity_size * 8 / len(sphere.vertices) < 0.5


def test_genus_and_components():
    torus = trimesh.creation.torus(1.0, 0.3, major_sections=16, minor_sections=9)
    box = trimesh.creation.box()
    vertices = np.concatenate([torus.vertices, box.vertices + 5, torus.vertices + 10])
    faces = np.concatenate(
        [torus.faces, box.faces + len(torus.vertices), torus.faces + len(torus.vertices) + len(box.vertices)]
    )
    for order in ORDERS:
        check_round_trip(vertices, faces, 1e-3, order)


def test_zero_faces_and_unreferenced_vertices():
    vertices = np.random.default_rng(1).normal(size=(7, 3))
    check_round_trip(vertices, np.zeros((0, 3), np.int64), 0.01, "input")
    check_round_trip(vertices, np.zeros((0, 3), np.int64), None, "canonical")
    check_round_trip(vertices, np.zeros((0, 3), np.int64), None, "vertices")
    check_round_trip(vertices[:1], np.zeros((0, 3), np.int64), 0.01, "input")
    check_round_trip(vertices, [[0, 1, 2]], 0.01, "input")
    check_round_trip(vertices, [[0, 1, 2]], 0.01, "vertices")


def test_welded_duplicates_keep_their_identity():
    # A soup: every face has its own three vertices, positions shared between faces.
    sphere = trimesh.creation.icosphere(subdivisions=2)
    vertices = sphere.vertices[sphere.faces.ravel()]
    faces = np.arange(len(vertices)).reshape(-1, 3)
    welded = check_round_trip(vertices, faces, 1e-3, "input")
    check_round_trip(vertices, faces, 1e-3, "canonical")
    check_round_trip(vertices, faces, 1e-3, "vertices")
    plain = encode_base_mesh(
        vertices[: len(vertices)] + np.arange(len(vertices))[:, None] * 1e-9, faces, step=1e-3, order="input"
    )
    assert len(welded.payload) < len(plain.payload)


@pytest.mark.slow
def test_seams_round_trip_and_cost_under_two_bits_per_seam_corner():
    """spec 8.2: a corner inherits the copy of the face across an edge unless the edge is a seam."""
    from rtcodec.mesh.codec import BASE_MESH_HEADER, HEADER_SIZE

    vertices, faces = seamed_sphere()
    for order in ORDERS:
        enc = check_round_trip(vertices, faces, 1e-3, order)
        assert enc.payload[0] == (4 if _nearest_flags(enc.payload) else 3)
    vertices, faces = seamed_sphere(extra_copies=False)
    enc = check_round_trip(vertices, faces, 1e-3, "input")
    weld_size = BASE_MESH_HEADER.parse(enc.payload[:HEADER_SIZE]).welds_size
    split = np.bincount(np.unique(vertices, axis=0, return_inverse=True)[1].ravel())
    welded = np.unique(vertices, axis=0, return_inverse=True)[1].ravel()
    seam_corner_count = int((split[welded[faces]] > 1).sum())
    # 188 corners of 32 split vertices: 40 bytes, 1.7 bits a corner (section 8.1's layout: 95 bytes)
    assert seam_corner_count == 188 and weld_size * 8 < 2 * seam_corner_count


def test_edge_predecessors_by_hand():
    from rtcodec.mesh.welds import edge_predecessors

    faces = np.array(
        [
            [0, 1, 2],  # no earlier faces
            [2, 1, 3],  # edge {2, 1} is face 0's
            [3, 1, 2],  # {3, 1} and {1, 2}: face 1's (the latest), {2, 3}: face 1's
            [4, 4, 2],  # {4, 4} never counts; {4, 2} new twice
            [2, 4, 0],
        ]
    )  # {2, 4}: face 3's; {4, 0} new; {0, 2}: face 0's
    np.testing.assert_array_equal(
        edge_predecessors(faces, 5), [[-1, -1, -1], [0, -1, -1], [1, 1, 1], [-1, -1, -1], [3, -1, 0]]
    )


@pytest.mark.slow
@given(st.integers(0, 2**32 - 1), st.integers(1, 4), st.sampled_from(ORDERS))
def test_random_seams_round_trip(seed, max_copies, order):
    """Vertices split into up to ``max_copies`` copies, faces choosing among them at random."""
    rng = np.random.default_rng(seed)
    sphere = trimesh.creation.icosphere(subdivisions=1)
    vertices = np.asarray(sphere.vertices)
    faces = np.asarray(sphere.faces, np.int64).copy()
    chosen = rng.choice(len(vertices), size=rng.integers(1, len(vertices)), replace=False)
    extra = []
    for v in chosen:
        copies = [v] + [len(vertices) + len(extra) + i for i in range(max_copies - 1)]
        extra += [v] * (max_copies - 1)
        corners = np.argwhere(faces == v)
        faces[corners[:, 0], corners[:, 1]] = rng.choice(copies, size=len(corners))
    check_round_trip(np.concatenate([vertices, vertices[extra]]), faces, 1e-3, order)


def test_a_few_duplicate_positions_are_not_welded():
    import struct

    from rtcodec.mesh.codec import WELD_MIN_SHARE

    sphere = trimesh.creation.icosphere(subdivisions=3)
    vertices = np.concatenate([sphere.vertices, sphere.vertices[:1]])  # vertex 0 twice: its corners move to the copy
    faces = np.asarray(sphere.faces).copy()
    faces[faces == 0] = len(vertices) - 1
    assert 1 < WELD_MIN_SHARE * len(vertices)
    enc = check_round_trip(vertices, faces, 1e-3, "input")
    (welded_count,) = struct.unpack_from("<I", enc.payload, 12)
    assert welded_count == len(vertices)


def test_lossless_keeps_special_float_bit_patterns():
    vertices = np.array([[0.0, -0.0, 1.5], [np.inf, -np.inf, 3.0], [np.nan, 1e-45, -2.0], [1.0, 2.0, 3.0]], np.float32)
    check_round_trip(vertices, [[0, 1, 2], [0, 2, 3]], None, "input")


def test_bad_arguments_raise_invalid_argument():
    vertices = np.zeros((3, 3))
    with pytest.raises(InvalidArgumentError):
        encode_base_mesh(vertices, [[0, 1, 3]], step=0.1)
    with pytest.raises(InvalidArgumentError):
        encode_base_mesh(vertices, [[0, 1, 2]], step=0.0)
    with pytest.raises(InvalidArgumentError):
        encode_base_mesh(np.array([[np.nan, 0, 0]]), np.zeros((0, 3), int), step=0.1)
    with pytest.raises(InvalidArgumentError):
        encode_base_mesh(np.zeros((0, 3)), np.zeros((0, 3), int), step=0.1)


def _primitive(kind: int, detail: int) -> trimesh.Trimesh:
    if kind == 0:
        return trimesh.creation.icosphere(subdivisions=detail % 3)
    if kind == 1:
        return trimesh.creation.box()
    if kind == 2:
        return trimesh.creation.cylinder(0.5, 1.0, sections=3 + detail)
    return trimesh.creation.torus(1.0, 0.3, major_sections=3 + detail, minor_sections=3 + detail % 5)


@st.composite
def triangulations(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    parts_v, parts_f, offset = [], [], 0
    for _ in range(draw(st.integers(1, 3))):
        mesh = _primitive(draw(st.integers(0, 3)), draw(st.integers(0, 9)))
        faces = np.asarray(mesh.faces, np.int64)
        holes = draw(st.floats(0.0, 0.6))
        faces = faces[rng.random(len(faces)) >= holes]
        parts_v.append(np.asarray(mesh.vertices) + rng.normal(size=3) * 3)
        parts_f.append(faces + offset)
        offset += len(mesh.vertices)
    vertices = np.concatenate(parts_v)
    faces = np.concatenate(parts_f).reshape(-1, 3)
    if len(faces) and draw(st.booleans()):  # duplicates, flipped duplicates, degenerate faces
        picks = faces[rng.integers(0, len(faces), size=draw(st.integers(1, 6)))]
        flip = rng.random(len(picks)) < 0.5
        picks[flip] = picks[flip][:, ::-1]
        degenerate = np.stack([picks[:, 0], picks[:, 0], picks[:, 1]], axis=1)
        faces = np.concatenate([faces, picks, degenerate[: draw(st.integers(0, 2))]])
    if draw(st.booleans()):  # unreferenced vertices
        vertices = np.concatenate([vertices, rng.normal(size=(draw(st.integers(1, 5)), 3))])
    if draw(st.booleans()):  # shuffle vertex order, face order and corner rotations
        perm = rng.permutation(len(vertices))
        inverse = np.empty_like(perm)
        inverse[perm] = np.arange(len(perm))
        vertices = vertices[perm]
        faces = inverse[faces]
        faces = faces[rng.permutation(len(faces))]
        shift = rng.integers(0, 3, size=len(faces))
        faces = np.take_along_axis(faces, (np.arange(3)[None, :] + shift[:, None]) % 3, axis=1)
    return vertices, faces.reshape(-1, 3)


@given(triangulations(), st.sampled_from([None, 1e-3, 0.05]), st.sampled_from(ORDERS))
def test_generated_triangulations_round_trip(mesh, step, order):
    vertices, faces = mesh
    check_round_trip(vertices, faces, step, order)


# Payloads written by the encoder of format version 1; decoding them must keep giving the same
# meshes (a format change that breaks them needs a new version number).
GOLDEN_BOX = bytes.fromhex(
    "010107000a0000000e0000000a0000000d00000012000000020000000200000002000000000000000000e0bf00000000"
    "0000e0bf000000000000e0bf7b14ae47e17a843f0c0000000e000000100000001d000000000000002f0000002df646bd"
    "2b60ff2033744ff00128b52ffd2004210000090100030128b52ffd200631000000020202000800b81e9aa51dd2c396db"
    "eb1317501fea1c62a1d7db3a3b7baf530cd8f0100000000c0000000700000001015a1e6f6a6006eb4353851947920001"
    "0d9bea4f6e0f931ebb33006e9c2f69f17c0d"
)
GOLDEN_WELDED_SOUP = bytes.fromhex(
    "01000b003c000000140000000c0000000c00000014000000010000000000000000000000e503460b8838ebbfe503460b"
    "8838ebbfe503460b8838ebbffca9f1d24d62503f0500000001000000010000003c00000020000000000000002d26ff01"
    "48000001ba4ba1c0f81345d83639227b8ea2809ca8ef84488d37fa54aa6142de1d9f68dee4feb7fb07d27dcf436b0cf7"
    "0f06a1538247ec7b2afb7c5cba2600120000000128b52ffd200c45000010040401001bc00200000000000000000000"
)
GOLDEN_SOUP_ORDER = [
    0,
    3,
    6,
    9,
    12,
    1,
    14,
    21,
    50,
    19,
    2,
    4,
    18,
    47,
    16,
    5,
    7,
    15,
    59,
    28,
    8,
    10,
    27,
    56,
    25,
    11,
    13,
    22,
    24,
    53,
    23,
    48,
    52,
    37,
    35,
    49,
    20,
    45,
    32,
    34,
    46,
    17,
    57,
    44,
    31,
    58,
    29,
    54,
    41,
    43,
    55,
    26,
    51,
    38,
    40,
    36,
    39,
    42,
    30,
    33,
]
GOLDEN_SOUP_FACES = [
    [0, 5, 10],
    [1, 11, 15],
    [2, 16, 20],
    [3, 21, 25],
    [6, 4, 26],
    [7, 27, 30],
    [8, 31, 35],
    [12, 9, 36],
    [13, 37, 40],
    [17, 14, 41],
    [18, 42, 45],
    [22, 19, 46],
    [23, 47, 50],
    [28, 24, 51],
    [32, 29, 52],
    [33, 53, 55],
    [56, 54, 48],
    [57, 49, 43],
    [58, 44, 38],
    [34, 59, 39],
]


def _golden_box():
    box = trimesh.creation.box()
    vertices = np.concatenate([box.vertices, [[0.25, 0.5, -0.125]], box.vertices[:1]])
    faces = np.asarray(box.faces, np.int64)[1:]
    faces = np.concatenate([faces, faces[:1], [[2, 2, 3]], [[9, 1, 2]]])
    return vertices, faces


def test_golden_payloads_still_decode():
    vertices, faces = _golden_box()
    positions, out_faces = decode_base_mesh(GOLDEN_BOX, max_vertex_count=100, max_face_count=100)
    np.testing.assert_array_equal(out_faces, faces)
    origin = vertices.min(axis=0)
    np.testing.assert_array_equal(positions, origin + np.rint((vertices - origin) / 0.01) * 0.01)

    ico = trimesh.creation.icosahedron()
    soup = np.asarray(ico.vertices)[ico.faces.ravel()]
    positions, out_faces = decode_base_mesh(GOLDEN_WELDED_SOUP, max_vertex_count=100, max_face_count=100)
    np.testing.assert_array_equal(out_faces, GOLDEN_SOUP_FACES)
    assert np.abs(positions - soup[GOLDEN_SOUP_ORDER]).max() <= 0.0005 + 1e-12
    assert len(np.unique(positions, axis=0)) == 12  # 60 corners of 12 welded positions


def _grid_coords(mesh, scale=1000.0):
    return np.rint(np.asarray(mesh.vertices) * scale).astype(np.int64), np.asarray(mesh.faces, np.int64)


def test_geometry_order_makes_parallelograms_available_and_keeps_copies_next_to_their_primary():
    from rtcodec.mesh.geometry import build_predictors, geometry_order

    coords, faces = _grid_coords(trimesh.creation.icosphere(3))
    n = len(coords)
    copy_of = np.full(n, -1, np.int64)
    copy_of[[50, 51, 400]] = [3, 3, 7]  # ids in faces, coordinates taken from the primary
    order = geometry_order(faces, n, copy_of)
    assert sorted(order.tolist()) == list(range(n))
    position = np.empty(n, np.int64)
    position[order] = np.arange(n)
    assert position[50] == position[3] + 1 and position[51] == position[3] + 2
    assert position[400] == position[7] + 1
    in_order = np.diff(build_predictors(position[faces], n).par_start)
    by_id = np.diff(build_predictors(faces, n).par_start)
    assert (in_order >= 2).mean() > 0.85 > 0.5 > (by_id >= 2).mean()


@pytest.mark.parametrize(
    "mesh",
    [
        trimesh.creation.box().subdivide().subdivide().subdivide(),
        trimesh.creation.cylinder(1, 2, sections=24).subdivide(),
    ],
)
def test_selected_parallelograms_win_on_creased_meshes_and_both_modes_decode(mesh):
    from rtcodec.mesh.geometry import MODE_FIXED, MODE_SELECTED, decode_coordinates, encode_coordinates

    coords, faces = _grid_coords(mesh)
    copy_of = np.full(len(coords), -1, np.int64)
    fixed = encode_coordinates(coords, faces, copy_of, mode=MODE_FIXED)
    selected = encode_coordinates(coords, faces, copy_of, mode=MODE_SELECTED)
    assert fixed[0] == MODE_FIXED and selected[0] == MODE_SELECTED
    assert len(selected) < 0.8 * len(fixed)
    assert encode_coordinates(coords, faces, copy_of) == selected
    for data in (fixed, selected):
        out = decode_coordinates(data, offset=0, faces=faces, copy_of=copy_of, value_bits=12)
        np.testing.assert_array_equal(out, coords)


def test_geometry_mode_byte_is_checked():
    from rtcodec.errors import CorruptDataError, TruncatedError
    from rtcodec.mesh.geometry import decode_coordinates, encode_coordinates

    coords, faces = _grid_coords(trimesh.creation.icosahedron())
    copy_of = np.full(len(coords), -1, np.int64)
    data = encode_coordinates(coords, faces, copy_of)
    with pytest.raises(CorruptDataError, match="geometry mode"):
        decode_coordinates(bytes([2]) + data[1:], offset=0, faces=faces, copy_of=copy_of, value_bits=12)
    with pytest.raises(TruncatedError, match="geometry mode"):
        decode_coordinates(b"", offset=0, faces=faces, copy_of=copy_of, value_bits=12)
    with pytest.raises(InvalidArgumentError):
        encode_coordinates(coords, faces, copy_of, mode=3)


def test_vertex_order_alone_costs_less_than_the_input_order_and_its_flags_are_checked():
    from rtcodec.errors import CorruptDataError
    from rtcodec.mesh.codec import _ORDER_HEADER, FLAG_CANONICAL_FACES, FLAG_KEEP_ORDER, HEADER_SIZE

    sphere = trimesh.creation.icosphere(subdivisions=3)
    rng = np.random.default_rng(5)
    faces = np.asarray(sphere.faces)[rng.permutation(len(sphere.faces))]
    sizes = {order: check_round_trip(sphere.vertices, faces, 1e-3, order) for order in ORDERS}
    assert sizes["canonical"].order_size == 0
    assert 0 < sizes["vertices"].order_size < 0.5 * sizes["input"].order_size
    payload = bytearray(sizes["vertices"].payload)
    assert payload[1] & FLAG_CANONICAL_FACES and payload[1] & FLAG_KEEP_ORDER
    limits = dict(max_vertex_count=len(sphere.vertices), max_face_count=len(faces))

    no_keep = bytearray(payload)
    no_keep[1] &= ~FLAG_KEEP_ORDER
    with pytest.raises(CorruptDataError, match="canonical_faces flag without keep_order"):
        decode_base_mesh(bytes(no_keep), **limits)
    order_offset = len(payload) - sizes["vertices"].order_size
    face_size, vertex_size, rotation_size = _ORDER_HEADER.unpack_from(payload, order_offset)
    assert face_size == rotation_size == 0 and vertex_size > 0
    claimed = bytearray(payload)
    _ORDER_HEADER.pack_into(claimed, order_offset, 1, vertex_size - 1, 0)
    with pytest.raises(CorruptDataError, match="face or rotation part with canonical faces"):
        decode_base_mesh(bytes(claimed), **limits)
    assert HEADER_SIZE < order_offset


def test_unknown_order_is_an_invalid_argument():
    with pytest.raises(InvalidArgumentError, match="order"):
        encode_base_mesh(np.eye(3), [[0, 1, 2]], step=0.1, order="faces")


def test_faces_in_a_surface_walk_order_are_coded_as_a_walk_and_its_flag_is_checked():
    from rtcodec.errors import CorruptDataError
    from rtcodec.mesh.codec import _ORDER_HEADER, FLAG_CANONICAL_FACES, FLAG_FACE_WALK, FLAG_KEEP_ORDER

    sphere = trimesh.creation.icosphere(subdivisions=3)
    faces = np.asarray(sphere.faces)
    order = np.asarray(trimesh.graph.traversals(sphere.face_adjacency, mode="dfs")[0])
    walked = check_round_trip(sphere.vertices, faces[order], 1e-3, "input")
    assert walked.payload[1] & FLAG_FACE_WALK
    shuffled = check_round_trip(sphere.vertices, faces[np.random.default_rng(1).permutation(len(faces))], 1e-3, "input")
    # a random order: a version-2 walk jumps by rank among the faces not placed, within 25% of log2(F!) bits
    face_size = _ORDER_HEADER.unpack_from(shuffled.payload, len(shuffled.payload) - shuffled.order_size)[0]
    assert face_size < 1.25 * math.lgamma(len(faces) + 1) / math.log(2) / 8
    assert walked.order_size < 0.8 * shuffled.order_size
    limits = dict(max_vertex_count=len(sphere.vertices), max_face_count=len(faces))
    for flags in (walked.payload[1] & ~FLAG_KEEP_ORDER, walked.payload[1] | FLAG_CANONICAL_FACES):
        bad = bytearray(walked.payload)
        bad[1] = flags
        with pytest.raises(CorruptDataError):
            decode_base_mesh(bytes(bad), **limits)


def _nearest_flags(payload: bytes) -> int:
    from rtcodec.mesh.codec import FLAG_NEAREST_FACE_JUMPS, FLAG_NEAREST_VERTEX_JUMPS

    return payload[1] & (FLAG_NEAREST_VERTEX_JUMPS | FLAG_NEAREST_FACE_JUMPS)


def test_payloads_with_nearest_jumps_are_version_4_with_welds_3_keeping_an_order_2_the_others_1():
    from rtcodec.errors import UnsupportedVersionError

    sphere = trimesh.creation.icosphere(subdivisions=2)
    soup_faces = np.arange(3 * len(sphere.faces)).reshape(-1, 3)
    soup = np.asarray(sphere.vertices)[sphere.faces.ravel()]  # every position used by 5 or 6 vertices
    limits = dict(max_vertex_count=len(soup), max_face_count=len(sphere.faces))
    cases = [
        (sphere.vertices, sphere.faces, "input", 2),
        (sphere.vertices, sphere.faces, "vertices", 2),
        (sphere.vertices, sphere.faces, "canonical", 1),
    ]
    cases += [(soup, soup_faces, order, 3) for order in ORDERS]
    for vertices, faces, order, version in cases:
        encoded = check_round_trip(vertices, faces, 1e-3, order)
        assert encoded.payload[0] == (4 if _nearest_flags(encoded.payload) else version), order
        for other in (0, 5, 255):
            bad = bytearray(encoded.payload)
            bad[0] = other
            with pytest.raises(UnsupportedVersionError, match="base-mesh version"):
                decode_base_mesh(bytes(bad), **limits)


def _separate_squares(side=16):
    """Squares with four vertices of their own each (UV seams everywhere) on a grid, vertices
    numbered row by row, faces square by square in a random order. The coder takes the squares in
    face order, so the vertex walk jumps at every square, to one next to the square before."""
    corners = np.array([[0.0, 0, 0], [0.9, 0, 0], [0.9, 0.9, 0], [0, 0.9, 0]])
    origins = np.array([[i, j, 0.3 * np.sin(i + j)] for i in range(side) for j in range(side)])
    vertices = (origins[:, None, :] + corners[None]).reshape(-1, 3)
    quads = np.arange(len(vertices)).reshape(-1, 4)
    faces = np.stack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=1)
    return vertices, faces[np.random.default_rng(4).permutation(len(faces))].reshape(-1, 3)


def _grid_by_alternate_rows(width=8, height=30):
    """A grid of squares listed along the even rows, then the odd ones, each row the other way from
    the one before: a face walk jumps at every row, to one two rows from where it left off."""
    ij = np.arange((width + 1) * (height + 1)).reshape(height + 1, width + 1)
    xy = np.stack(np.meshgrid(np.arange(width + 1.0), np.arange(height + 1.0)), -1).reshape(-1, 2)
    vertices = np.c_[xy, 0.2 * np.sin(xy[:, 0]) * np.cos(xy[:, 1])]
    faces = []
    for row in [*range(0, height, 2), *range(1, height, 2)]:
        for column in range(width) if row // 2 % 2 == 0 else range(width - 1, -1, -1):
            a, b, c, d = ij[row, column], ij[row, column + 1], ij[row + 1, column + 1], ij[row + 1, column]
            faces += [[a, b, c], [a, c, d]]
    return vertices, np.array(faces)


def test_nearest_jumps_are_written_where_they_pay_and_their_flags_are_checked():
    """spec 9.4: version 4, bits 4 and 5; both orders of the squares take nearest jumps."""
    from rtcodec.errors import UnsupportedVersionError
    from rtcodec.mesh.codec import FLAG_FACE_WALK, FLAG_NEAREST_FACE_JUMPS, FLAG_NEAREST_VERTEX_JUMPS

    for (vertices, faces), order, flags in (
        (_separate_squares(), "vertices", FLAG_NEAREST_VERTEX_JUMPS),
        (_grid_by_alternate_rows(), "input", FLAG_NEAREST_FACE_JUMPS),
    ):
        limits = dict(max_vertex_count=len(vertices), max_face_count=len(faces))
        encoded = check_round_trip(vertices, faces, 1e-3, order)
        assert encoded.payload[0] == 4 and encoded.payload[1] & flags == flags, order
        for version in (2, 3):  # bits 4 and 5 are unknown flags there
            bad = bytearray(encoded.payload)
            bad[0] = version
            with pytest.raises(CorruptDataError, match="unknown flag bits"):
                decode_base_mesh(bytes(bad), **limits)
        bad = bytearray(encoded.payload)
        bad[1] &= ~(FLAG_NEAREST_VERTEX_JUMPS | FLAG_NEAREST_FACE_JUMPS)
        with pytest.raises(CorruptDataError, match="version 4 without nearest jumps"):
            decode_base_mesh(bytes(bad), **limits)
    bad = bytearray(encoded.payload)
    bad[1] = (bad[1] & ~FLAG_FACE_WALK) | FLAG_NEAREST_FACE_JUMPS
    with pytest.raises(CorruptDataError, match="nearest face jumps without face_walk"):
        decode_base_mesh(bytes(bad), **limits)
    with pytest.raises(UnsupportedVersionError):
        decode_base_mesh(bytes([5]) + encoded.payload[1:], **limits)


def test_nearest_jumps_on_the_vertex_part_need_a_vertex_walk():
    from rtcodec.mesh.codec import _ORDER_HEADER, FLAG_NEAREST_VERTEX_JUMPS, HEADER_SIZE

    vertices, faces = _separate_squares(4)
    encoded = check_round_trip(vertices, faces, 1e-3, "vertices")
    assert encoded.payload[1] & FLAG_NEAREST_VERTEX_JUMPS
    order_at = len(encoded.payload) - encoded.order_size
    face_size, vertex_size, _ = _ORDER_HEADER.unpack_from(encoded.payload, order_at)
    coding_at = order_at + _ORDER_HEADER.size + face_size
    assert encoded.payload[coding_at] == 1 and HEADER_SIZE < coding_at
    bad = bytearray(encoded.payload)
    bad[coding_at] = 0  # ranks
    with pytest.raises(CorruptDataError, match="nearest vertex jumps without a vertex walk"):
        decode_base_mesh(bytes(bad), max_vertex_count=len(vertices), max_face_count=len(faces))


def test_lossless_payloads_with_infinite_positions_take_rank_jumps():
    # spec 9.4 needs finite points: the writer does not offer nearest jumps then
    vertices, faces = _separate_squares(6)
    vertices[5] = np.inf
    encoded = check_round_trip(vertices, faces, None, "vertices")
    assert not _nearest_flags(encoded.payload)
    assert _nearest_flags(check_round_trip(_separate_squares(6)[0], faces, None, "vertices").payload)


def test_version_2_rotation_contexts_follow_the_corners_shared_and_used_before():
    from rtcodec.mesh.codec import _lexmin_rotation, _rotation_contexts

    # spec 9 step 3, by hand: corners g_0..g_2 from each face's smallest rotation; state 2: in the
    # face before, 1: in an earlier face only, 0: new; context = state_0 + 3 state_1 + 9 state_2
    faces = np.array(
        [
            [5, 1, 2],  # g = 1 2 5; all new
            [2, 1, 3],  # g = 1 3 2; 1 and 2 in the face before: 2 0 2
            [4, 0, 3],  # g = 0 3 4; 3 in the face before: 0 2 0
            [0, 5, 4],
        ]
    )  # g = 0 5 4; 0 and 4 in the face before, 5 in face 0: 2 1 2
    lexmin, _ = _lexmin_rotation(faces)
    np.testing.assert_array_equal(_rotation_contexts(faces, lexmin, 6), [0, 2 + 9 * 2, 3 * 2, 2 + 3 + 9 * 2])


def test_welds_are_the_same_bytes_whatever_the_table_chunk(monkeypatch):
    """The corner tables of spec 8.2 are built a chunk of faces at a time; chunk borders change nothing."""
    from rtcodec.mesh import welds

    vertices, faces = seamed_sphere(2)
    whole = encode_base_mesh(vertices, faces, step=1e-3, order="input").payload
    monkeypatch.setattr(welds, "_CHUNK_FACE_COUNT", 5)
    chunked = encode_base_mesh(vertices, faces, step=1e-3, order="input").payload
    assert chunked == whole
    np.testing.assert_array_equal(
        decode_base_mesh(whole, max_vertex_count=len(vertices), max_face_count=len(faces))[1], faces
    )  # decoded five faces' tables at a time


def test_a_walk_whose_nearest_search_would_go_past_the_budget_keeps_rank_jumps(monkeypatch):
    from rtcodec.mesh import walk

    vertices, faces = _separate_squares()
    assert _nearest_flags(check_round_trip(vertices, faces, 1e-3, "vertices").payload)
    monkeypatch.setattr(walk._Nearest, "BUDGET_PER_ITEM", 0)
    monkeypatch.setattr(walk._Nearest, "BUDGET_BASE", 10)
    monkeypatch.setattr(walk._Nearest, "needs_counting", lambda self: True)
    assert not _nearest_flags(check_round_trip(vertices, faces, 1e-3, "vertices").payload)
