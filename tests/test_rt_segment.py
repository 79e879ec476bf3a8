"""Spatial segmentation + temporal aggregation: the error bound, pieces found, edge cases."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from rtcodec.errors import InvalidArgumentError
from rtcodec.rt.basis import rotation_matrices
from rtcodec.rt.segment import segment

SEGMENTERS = ["grow", "paper"]
METRICS = ["max", "l2"]


def tumbling_bodies(body_count, frame_count, seed, *, subdivisions=1, spacing=10.0, noise=0.0):
    """``(frames, base, faces, body_of_vertex)``: icospheres, each under its own random rigid motion."""
    rng = np.random.default_rng(seed)
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    per_body = len(sphere.vertices)
    base = np.concatenate([sphere.vertices * (1.0 + 0.3 * k) + [spacing * k, 0, 0] for k in range(body_count)])
    faces = np.concatenate([sphere.faces + per_body * k for k in range(body_count)]).astype(np.int32)
    frames = np.empty((frame_count, base.shape[0], 3))
    for k in range(body_count):
        part = slice(per_body * k, per_body * (k + 1))
        centre = base[part].mean(axis=0)
        rotations = Rotation.random(frame_count, random_state=int(rng.integers(2**31))).as_matrix()
        shifts = rng.normal(size=(frame_count, 3)) * 3.0
        frames[:, part] = np.einsum("fij,nj->fni", rotations, base[part] - centre) + centre + shifts[:, None]
    frames += rng.normal(size=frames.shape) * noise
    # float32-valued like real input, so tol = 0 can be met exactly by small vertices
    return _f32(frames), _f32(base), faces, np.repeat(np.arange(body_count), per_body)


def _f32(array):
    return array.astype(np.float32).astype(np.float64)


def errors(basis, frames):
    return np.linalg.norm(basis.reconstruct() - frames, axis=2)


def e2(basis, frames):
    return float(np.sqrt((errors(basis, frames) ** 2).mean(axis=1)).mean())


def assert_bound(basis, frames, tol, metric):
    basis.check()
    if metric == "max":
        assert errors(basis, frames).max(initial=0.0) <= tol
    else:
        assert e2(basis, frames) <= tol


def test_independent_rigid_bodies_give_exactly_one_piece_each():
    frames, base, faces, body = tumbling_bodies(5, 12, seed=1, noise=1e-4)
    tol = 0.01
    basis = segment(frames, base, faces, tol=tol)
    assert basis.piece_count == 5
    assert basis.small_vertex_count == 0
    assert errors(basis, frames).max() <= tol
    # each piece is exactly one body
    for k in range(5):
        assert np.unique(basis.labels[body == k]).size == 1
    assert np.unique(basis.labels).size == 5
    np.testing.assert_allclose(np.linalg.det(rotation_matrices(basis.rotvecs)), 1.0)


@pytest.mark.parametrize("segmenter", SEGMENTERS)
@pytest.mark.parametrize("metric", METRICS)
def test_bound_holds_on_tumbling_bodies(segmenter, metric):
    frames, base, faces, _ = tumbling_bodies(3, 6, seed=2, subdivisions=0, noise=3e-3)
    for tol in (0.0, 0.002, 0.01, 0.5):
        basis = segment(frames, base, faces, tol=tol, metric=metric, segmenter=segmenter)
        assert_bound(basis, frames, tol, metric)


@st.composite
def piecewise_rigid(draw):
    """Random small piecewise-rigid animation with noise, some non-rigid vertices, random faces."""
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    frame_count = draw(st.integers(1, 6))
    body_sizes = draw(st.lists(st.integers(1, 12), min_size=1, max_size=3))
    loose = draw(st.integers(0, 4))
    noise = draw(st.sampled_from([0.0, 1e-3, 1e-2, 5e-2]))
    parts = []
    for size in body_sizes:
        points = rng.normal(size=(size, 3))
        rotations = Rotation.random(frame_count, random_state=int(rng.integers(2**31))).as_matrix()
        shifts = rng.normal(size=(frame_count, 1, 3))
        parts.append((points, np.einsum("fij,nj->fni", rotations, points) + shifts))
    parts.append((rng.normal(size=(loose, 3)), rng.normal(size=(frame_count, loose, 3))))
    base = np.concatenate([p[0] for p in parts])
    frames = np.concatenate([p[1] for p in parts], axis=1) + rng.normal(size=(frame_count, base.shape[0], 3)) * noise
    vertex_count = base.shape[0]
    face_count = draw(st.integers(0, 2 * vertex_count)) if vertex_count else 0
    faces = rng.integers(0, max(vertex_count, 1), size=(face_count, 3)).astype(np.int32)
    if draw(st.booleans()):  # the base is a frame of the window (as for window 0) or a separate mesh
        base = frames[0].copy()
    tol = draw(st.sampled_from([0.0, 1e-3, 1e-2, 0.05, 0.2, 1.0]))
    return _f32(frames), _f32(base), faces, tol


@pytest.mark.parametrize("segmenter", SEGMENTERS)
@pytest.mark.parametrize("metric", METRICS)
@given(case=piecewise_rigid())
def test_bound_holds_on_random_piecewise_rigid_animations(segmenter, metric, case):
    frames, base, faces, tol = case
    basis = segment(frames, base, faces, tol=tol, metric=metric, segmenter=segmenter)
    assert_bound(basis, frames, tol, metric)
    assert np.all(np.bincount(basis.labels[basis.labels >= 0], minlength=basis.piece_count) >= 3)


def test_l2_uses_its_slack_where_max_cannot():
    """Noise with RMS below tol but peaks above it: l2 keeps one piece, max must drop vertices."""
    rng = np.random.default_rng(7)
    sphere = trimesh.creation.icosphere(subdivisions=2)
    base = sphere.vertices * 5.0
    rotations = Rotation.random(4, random_state=8).as_matrix()
    frames = np.einsum("fij,nj->fni", rotations, base) + rng.normal(size=(4, len(base), 3)) * 0.01
    tol = 0.03  # per-vertex noise ~ 0.017 RMS, peaks ~ 0.06
    by_l2 = segment(frames, base, sphere.faces, tol=tol, metric="l2")
    by_max = segment(frames, base, sphere.faces, tol=tol, metric="max")
    assert by_l2.piece_count == 1 and by_l2.small_vertex_count == 0
    assert e2(by_l2, frames) <= tol < errors(by_l2, frames).max()
    assert errors(by_max, frames).max() <= tol
    assert by_max.piece_count + by_max.small_vertex_count > 1


@pytest.mark.parametrize("segmenter", SEGMENTERS)
def test_one_frame(segmenter):
    frames, base, faces, _ = tumbling_bodies(2, 1, seed=3)
    basis = segment(frames, base, faces, tol=1e-6, segmenter=segmenter)
    assert basis.frame_count == 1 and basis.key_count == basis.piece_count
    assert errors(basis, frames).max() <= 1e-6
    if segmenter == "grow":
        assert basis.piece_count == 2 and basis.small_vertex_count == 0


@pytest.mark.parametrize("segmenter", SEGMENTERS)
@pytest.mark.parametrize("vertex_count", [0, 1, 2])
def test_fewer_than_three_vertices_are_small(segmenter, vertex_count):
    frames = _f32(np.random.default_rng(4).normal(size=(3, vertex_count, 3)))
    basis = segment(frames, frames[0], np.zeros((0, 3), np.int32), tol=1.0, segmenter=segmenter)
    assert basis.piece_count == 0 and basis.small_vertex_count == vertex_count
    np.testing.assert_array_equal(basis.reconstruct(), frames)


@pytest.mark.parametrize("segmenter", SEGMENTERS)
def test_static_animation_is_one_piece_with_one_key(segmenter):
    sphere = trimesh.creation.icosphere(subdivisions=1)
    frames = np.broadcast_to(sphere.vertices, (10,) + sphere.vertices.shape).copy()
    basis = segment(frames, sphere.vertices, sphere.faces, tol=1e-9, segmenter=segmenter)
    assert basis.piece_count == 1 and basis.key_count == 1 and basis.small_vertex_count == 0
    assert errors(basis, frames).max() <= 1e-9


def test_key_held_while_still_then_renewed_while_moving():
    sphere = trimesh.creation.icosphere(subdivisions=1)
    rotations = Rotation.from_rotvec(np.outer(np.maximum(np.arange(10) - 4, 0), [0, 0, 0.1])).as_matrix()
    frames = np.einsum("fij,nj->fni", rotations, sphere.vertices)  # still for frames 0..4, then turning
    basis = segment(frames, sphere.vertices, sphere.faces, tol=1e-6)
    assert basis.piece_count == 1
    np.testing.assert_array_equal(basis.key_frames, [0, 5, 6, 7, 8, 9])
    assert basis.rts_kept_percent == pytest.approx(60.0)


@pytest.mark.parametrize("segmenter", SEGMENTERS)
@pytest.mark.parametrize("shape", ["collinear", "coplanar"])
def test_degenerate_pieces(segmenter, shape):
    t = np.linspace(0.0, 1.0, 8)
    if shape == "collinear":
        points = np.outer(t, [1.0, 2.0, 3.0])
        faces = np.array([[i, i + 1, i + 2] for i in range(6)], np.int32)
    else:
        grid = np.stack(np.meshgrid(t, t), -1).reshape(-1, 2)
        points = np.column_stack([grid, np.zeros(len(grid))])
        faces = trimesh.Trimesh(points, process=False).faces  # empty: the graph falls back on neighbours
    rotations = Rotation.random(5, random_state=9).as_matrix()
    frames = np.einsum("fij,nj->fni", rotations, points) + 2.0
    basis = segment(frames, points, faces, tol=1e-6, segmenter=segmenter)
    assert_bound(basis, frames, 1e-6, "max")
    assert basis.piece_count == 1 and basis.small_vertex_count == 0
    assert np.all(np.isfinite(basis.rotvecs))


@pytest.mark.parametrize("segmenter", SEGMENTERS)
def test_mirrored_motion_never_reflects(segmenter):
    sphere = trimesh.creation.icosphere(subdivisions=1)
    mirror = np.array([[1.0, 1.0, 1.0], [-1.0, 1.0, 1.0], [1.0, -1.0, 1.0], [1.0, 1.0, 1.0]])
    frames = sphere.vertices[None] * mirror[:, None, :]
    tol = 0.05
    basis = segment(frames, sphere.vertices, sphere.faces, tol=tol, segmenter=segmenter)
    assert_bound(basis, frames, tol, "max")
    # a mirror image is not a rigid motion of the whole sphere: it must be split
    assert basis.piece_count + basis.small_vertex_count > 1
    np.testing.assert_allclose(np.linalg.det(rotation_matrices(basis.rotvecs)), 1.0)


@pytest.mark.parametrize("segmenter", SEGMENTERS)
def test_far_offset_coordinates(segmenter):
    frames, base, faces, _ = tumbling_bodies(2, 5, seed=10)
    tol = 1e-4
    basis = segment(frames + 1e6, base + 1e6, faces, tol=tol, segmenter=segmenter)
    assert_bound(basis, frames + 1e6, tol, "max")
    assert basis.piece_count == 2 and basis.small_vertex_count == 0


@pytest.mark.parametrize("segmenter", SEGMENTERS)
def test_zero_tolerance_is_lossless(segmenter):
    frames, base, faces, _ = tumbling_bodies(2, 4, seed=11, subdivisions=0)
    basis = segment(frames, frames[0], faces, tol=0.0, segmenter=segmenter)
    np.testing.assert_array_equal(basis.reconstruct(), frames)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(tol=-0.1),
        dict(tol=float("nan")),
        dict(tol="x"),
        dict(tol=0.1, metric="l1"),
        dict(tol=0.1, segmenter="magic"),
    ],
)
def test_bad_arguments_raise(kwargs):
    frames, base, faces, _ = tumbling_bodies(1, 2, seed=12)
    with pytest.raises(InvalidArgumentError):
        segment(frames, base, faces, **kwargs)


@pytest.mark.parametrize(
    "frames, base, faces",
    [
        (np.zeros((0, 4, 3)), np.zeros((4, 3)), np.zeros((0, 3), np.int32)),  # no frames
        (np.zeros((2, 4, 3)), np.zeros((5, 3)), np.zeros((0, 3), np.int32)),  # base of the wrong size
        (np.full((2, 4, 3), np.nan), np.zeros((4, 3)), np.zeros((0, 3), np.int32)),  # NaN positions
        (np.zeros((2, 4, 3)), np.zeros((4, 3)), np.array([[0, 1, 4]], np.int32)),  # face out of range
        (np.zeros((2, 4, 3)), np.zeros((4, 3)), np.array([[0, 1]], np.int32)),  # not triangles
    ],
)
def test_bad_arrays_raise(frames, base, faces):
    with pytest.raises(InvalidArgumentError):
        segment(frames, base, faces, tol=0.1)


@pytest.mark.parametrize("segmenter", SEGMENTERS)
def test_deterministic(segmenter):
    frames, base, faces, _ = tumbling_bodies(3, 6, seed=13, noise=5e-3)
    first = segment(frames, base, faces, tol=0.01, segmenter=segmenter)
    second = segment(frames.copy(), base.copy(), faces.copy(), tol=0.01, segmenter=segmenter)
    for name in (
        "labels",
        "pivots",
        "key_offsets",
        "key_frames",
        "rotvecs",
        "translations",
        "small_vertices",
        "small_displacements",
    ):
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name))


def test_grow_beats_paper_rule_on_tumbling_bodies():
    frames, base, faces, _ = tumbling_bodies(5, 8, seed=14, noise=1e-4)
    grown = segment(frames, base, faces, tol=0.01, segmenter="grow")
    paper = segment(frames, base, faces, tol=0.01, segmenter="paper")
    assert (grown.piece_count, grown.small_vertex_count) == (5, 0)
    assert grown.small_vertex_count <= paper.small_vertex_count
    assert paper.piece_count >= 5


def test_leftover_vertices_sharing_no_edge_still_form_a_piece():
    """A rigid tetrahedron whose corners have mesh edges only to another body's vertices."""
    frames, base, faces, _ = tumbling_bodies(1, 6, seed=15)
    corners = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]) + [0.0, 0.0, 1.5]
    rotations = Rotation.random(6, random_state=16).as_matrix()
    moved = np.einsum("fij,nj->fni", rotations, corners) + np.arange(6.0)[:, None, None]
    first = base.shape[0]
    tie_faces = np.array([[first + i, i, i + 1] for i in range(4)], np.int32)
    frames = np.concatenate([frames, _f32(moved)], axis=1)
    base = np.concatenate([base, _f32(corners)])
    basis = segment(frames, base, np.concatenate([faces, tie_faces]), tol=1e-4)
    assert_bound(basis, frames, 1e-4, "max")
    assert (basis.piece_count, basis.small_vertex_count) == (2, 0)
    assert np.unique(basis.labels[first:]).size == 1


def _leftover_scene(frame_count=40, tol=0.01, seed=17):
    """A rotating sphere, a cloud of randomly moving vertices, and two rigid triples hidden in the cloud.

    Triple A moves with the sphere plus a slow world drift (10 tol over the animation), and has
    mesh edges only to the sphere; triple B has its own random rigid motion and no edges. The triples'
    corners are far apart inside the cloud, so only the small-groups step can find them.
    """
    rng = np.random.default_rng(seed)
    sphere = trimesh.creation.icosphere(subdivisions=1)
    rotations = Rotation.random(frame_count, random_state=seed).as_matrix()

    def with_sphere(points):
        return np.einsum("fij,nj->fni", rotations, points)

    cloud = rng.uniform(-6.0, 6.0, size=(200, 3)) + [0.0, 0.0, 10.0]
    corners_a = np.array([[-5.0, -5, 5], [5, -5, 5], [0, 5, 15]])
    corners_b = np.array([[-5.0, 5, 15], [5, 5, 5], [0, -5, 15]])
    drift = np.linspace(0.0, 10.0 * tol, frame_count)[:, None, None] * [1.0, 0.0, 0.0]
    own = Rotation.random(frame_count, random_state=seed + 1).as_matrix()
    frames = np.concatenate(
        [
            with_sphere(sphere.vertices),
            cloud[None] + rng.normal(size=(frame_count, cloud.shape[0], 3)),
            with_sphere(corners_a) + drift,
            np.einsum("fij,nj->fni", own, corners_b - corners_b.mean(axis=0)) + rng.normal(size=(frame_count, 1, 3)),
        ],
        axis=1,
    )
    base = np.concatenate([sphere.vertices, cloud, corners_a, corners_b - corners_b.mean(axis=0)])
    first_a = len(sphere.vertices) + cloud.shape[0]
    ties = np.array([[first_a + k, k, k + 1] for k in range(3)], np.int32)
    faces = np.concatenate([sphere.faces, ties]).astype(np.int32)
    return _f32(frames), _f32(base), faces, np.arange(first_a, first_a + 3), np.arange(first_a + 3, first_a + 6)


@pytest.mark.parametrize(
    "small_groups, prune, found_a, found_b",
    [
        (True, False, True, True),  # step 8 finds both
        (True, True, False, True),  # A's keys (one a frame) cost more than its 3 held vertices; B's do not
        (False, False, False, False),  # the earlier steps cannot find either
    ],
)
def test_small_groups_find_rigid_triples_hidden_among_leftovers(small_groups, prune, found_a, found_b):
    tol = 0.01
    frames, base, faces, triple_a, triple_b = _leftover_scene(tol=tol)
    basis = segment(frames, base, faces, tol=tol, small_groups=small_groups, prune_small_pieces=prune)
    assert_bound(basis, frames, tol, "max")
    for triple, found in ((triple_a, found_a), (triple_b, found_b)):
        labels = basis.labels[triple]
        if found:  # one piece of exactly these three
            assert labels[0] >= 0 and np.all(labels == labels[0])
            assert np.count_nonzero(basis.labels == labels[0]) == 3
        else:
            assert np.all(labels == -1)
    # the sphere is one piece and the randomly moving cloud stays small
    assert np.unique(basis.labels[:42]).size == 1 and basis.labels[0] >= 0
    assert np.all(basis.labels[42:242] == -1)


@pytest.mark.parametrize("kwargs", [dict(small_groups="all"), dict(prune_small_pieces=1)])
def test_non_bool_flags_raise(kwargs):
    frames, base, faces, _ = tumbling_bodies(1, 2, seed=12)
    with pytest.raises(InvalidArgumentError):
        segment(frames, base, faces, tol=0.1, **kwargs)


def test_pruning_demotes_a_small_piece_whose_keys_cost_more_than_held_small_vertices():
    """A 4-vertex piece riding on the sphere with a slow drift: one key a frame vs a few small changes."""
    frame_count, tol = 40, 0.01
    sphere = trimesh.creation.icosphere(subdivisions=1)
    rotations = Rotation.random(frame_count, random_state=21).as_matrix()
    cap = np.array([[0.0, 0, 1.6], [0.3, 0, 1.6], [0, 0.3, 1.6], [0, 0, 1.9]])
    drift = np.linspace(0.0, 10.0 * tol, frame_count)[:, None, None] * [0.0, 1.0, 0.0]
    base = np.concatenate([sphere.vertices, cap])
    frames = np.einsum("fij,nj->fni", rotations, base)
    frames[:, 42:] += drift
    faces = np.concatenate([sphere.faces, [[42, 43, 44], [42, 44, 45]], [[v, 0, 1] for v in range(42, 46)]]).astype(
        np.int32
    )
    frames, base = _f32(frames), _f32(base)
    kept = segment(frames, base, faces, tol=tol)
    pruned = segment(frames, base, faces, tol=tol, prune_small_pieces=True)
    assert kept.piece_count == 2 and np.unique(kept.labels[42:]).size == 1 and kept.labels[42] >= 0
    # no vertex is small in `kept`, so pruning would open a small table: nothing is tested
    assert pruned.piece_count == 2
    # with one vertex small anyway (random motion), the drifting cap is demoted
    loose = np.random.default_rng(22).normal(size=(frame_count, 1, 3)) * 5.0
    frames = np.concatenate([frames, _f32(loose)], axis=1)
    base = np.concatenate([base, _f32(loose[0])])
    kept = segment(frames, base, faces, tol=tol)
    pruned = segment(frames, base, faces, tol=tol, prune_small_pieces=True)
    assert kept.piece_count == 2 and kept.small_vertex_count == 1
    assert pruned.piece_count == 1 and np.all(pruned.labels[42:] == -1)
    assert_bound(pruned, frames, tol, "max")


@pytest.mark.parametrize("metric", METRICS)
@pytest.mark.parametrize("small_groups, prune", [(True, True), (False, True), (False, False)])
@given(case=piecewise_rigid())
def test_bound_holds_with_every_flag_setting(metric, small_groups, prune, case):
    frames, base, faces, tol = case
    basis = segment(frames, base, faces, tol=tol, metric=metric, small_groups=small_groups, prune_small_pieces=prune)
    assert_bound(basis, frames, tol, metric)
    assert np.all(np.bincount(basis.labels[basis.labels >= 0], minlength=basis.piece_count) >= 3)


def test_tidy_moves_an_island_vertex_only_where_the_other_piece_holds_it():
    """Step 10: vertex ``pivot`` (labelled piece 1 inside piece 0's region) fits both pieces'
    motions, so it moves to piece 0; vertex ``follower`` moves with piece 1 only, so it stays."""
    from synthetic import grid_mesh

    from rtcodec.graph.labels import neighbour_csr
    from rtcodec.rt.segment import _adjacency, _GrowSegmenter

    base, faces = grid_mesh(6, 6)
    pivot, follower = 13, 19  # (row 2, column 1) and (row 3, column 1): deep in the left half
    right = base[:, 0] >= 3
    turn = Rotation.from_rotvec([0.0, 0.0, 0.5]).as_matrix()
    frames = np.repeat(base[None], 4, axis=0)
    for f in range(1, 4):
        moved = (base - base[pivot]) @ np.linalg.matrix_power(turn, f).T + base[pivot]  # piece 1: about pivot
        frames[f, right] = moved[right]
        frames[f, follower] = moved[follower]
    tol = 0.01
    segmenter = _GrowSegmenter(
        base,
        np.ascontiguousarray(frames.transpose(1, 0, 2)),
        _adjacency(faces, base),
        tol**2,
        "max",
        label_neighbours=neighbour_csr(base, faces),
    )
    piece_1 = np.flatnonzero(right | (np.arange(36) == pivot) | (np.arange(36) == follower))
    members = [np.setdiff1d(np.arange(36), piece_1), piece_1]
    fits = [segmenter._fit(m) for m in members]
    tidy = segmenter._tidy(members, fits)
    assert pivot in tidy[0] and follower in tidy[1]
    assert sorted(np.concatenate(tidy).tolist()) == list(range(36))
    for piece, vertices in enumerate(tidy):  # the transforms still hold every member
        assert (segmenter._sq(fits[piece], vertices) <= tol**2).all()
