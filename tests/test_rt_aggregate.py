"""Section 6 pieces on their own: criteria, the refit repair, key aggregation, basis building."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rtcodec.rt.aggregate import aggregate_keys, build_basis, frames_fit, refit_pieces


def _cluster_and_far_point():
    """Ten points near the origin pushed +0.9 in x, one far point on the x axis pushed -0.9.

    Translating by 0 keeps every point within 0.9; the least-squares refit moves
    the cluster's error down and the far point's up past 1 (rotation cannot absorb
    a radial push).
    """
    rng = np.random.default_rng(0)
    base = np.concatenate([rng.normal(size=(10, 3)) * 0.1, [[20.0, 0.0, 0.0]]])
    frames = base[None].copy()
    frames[0, :10, 0] += 0.9
    frames[0, 10, 0] -= 0.9
    return base, frames


def test_frames_fit_criteria():
    sq = np.array([[0.5, 0.9, 1.2], [0.1, 0.2, 0.3]])
    np.testing.assert_array_equal(frames_fit(sq, 1.0, "max"), [False, True])
    np.testing.assert_array_equal(frames_fit(sq, 0.9, "l2"), [True, True])  # 2.6 <= 2.7
    np.testing.assert_array_equal(frames_fit(sq, 0.8, "l2"), [False, True])  # 2.6 > 2.4
    np.testing.assert_array_equal(frames_fit(np.zeros((2, 0)), 0.0, "max"), [True, True])


def test_refit_that_breaks_max_bound_falls_back_to_the_fit_that_worked():
    base, frames = _cluster_and_far_point()
    by_vertex = frames.transpose(1, 0, 2)
    vertices = np.arange(11)
    fallback = (np.eye(3)[None], np.zeros((1, 3)), np.zeros((1, 3)))  # identity: errors 0.9
    members, fits, dropped = refit_pieces(base, by_vertex, [vertices], [fallback], tol_squared=1.0, metric="max")
    assert dropped.size == 0
    np.testing.assert_array_equal(members[0], vertices)
    np.testing.assert_array_equal(fits[0][0], fallback[0])
    # without a fallback the far vertex is dropped instead
    members, fits, dropped = refit_pieces(base, by_vertex, [vertices], [None], tol_squared=1.0, metric="max")
    np.testing.assert_array_equal(dropped, [10])
    np.testing.assert_array_equal(members[0], np.arange(10))


def test_refit_drops_pieces_that_fall_below_three_vertices():
    base = np.array([[0.0, 0, 0], [1.0, 0, 0], [0.0, 1, 0]])
    frames = np.array([[[0.0, 0, 0], [3.0, 0, 0], [0.0, 0.2, 0]]])
    members, fits, dropped = refit_pieces(
        base, frames.transpose(1, 0, 2), [np.arange(3)], [None], tol_squared=0.01, metric="max"
    )
    assert members == [] and fits == []
    np.testing.assert_array_equal(dropped, [0, 1, 2])


def test_aggregation_holds_keys_per_piece_and_basis_reconstructs():
    rng = np.random.default_rng(1)
    base = rng.normal(size=(8, 3))
    members = [np.arange(4), np.arange(4, 8)]
    frame_count = 6
    turn = Rotation.from_rotvec(np.outer(np.arange(frame_count), [0.0, 0.0, 0.2])).as_matrix()
    still = np.broadcast_to(np.eye(3), (frame_count, 3, 3))
    frames = np.empty((frame_count, 8, 3))
    frames[:, :4] = np.einsum("fij,nj->fni", still, base[:4])  # piece 0 never moves
    frames[:, 4:] = np.einsum("fij,nj->fni", turn, base[4:]) + 5.0  # piece 1 turns every frame
    fits = []
    for vertices, rotations in zip(members, (still, turn), strict=False):
        offset = 0.0 if vertices[0] == 0 else 5.0
        fits.append((np.array(rotations), np.zeros((frame_count, 3)), np.full((frame_count, 3), offset)))
    is_key = aggregate_keys(base, frames, members, fits, tol_squared=1e-12, metric="max")
    np.testing.assert_array_equal(is_key[:, 0], [True] + [False] * 5)
    np.testing.assert_array_equal(is_key[:, 1], [True] * 6)
    basis = build_basis(base, frames, members, fits, is_key)
    basis.check()
    assert basis.key_count == 7
    np.testing.assert_allclose(basis.pivots[1], base[4:].mean(axis=0))
    np.testing.assert_allclose(basis.reconstruct(), frames, atol=1e-12)


@pytest.mark.parametrize("metric", ["max", "l2"])
def test_loose_tolerance_keeps_one_key(metric):
    base = np.eye(3) * 2.0
    frames = base[None] + np.linspace(0.0, 0.1, 5)[:, None, None]
    fits = [
        (
            np.broadcast_to(np.eye(3), (5, 3, 3)).copy(),
            np.zeros((5, 3)),
            np.linspace(0.0, 0.1, 5)[:, None].repeat(3, axis=1),
        )
    ]
    is_key = aggregate_keys(base, frames, [np.arange(3)], fits, tol_squared=1.0, metric=metric)
    assert is_key.sum() == 1
