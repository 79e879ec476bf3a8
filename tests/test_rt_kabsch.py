"""Weighted Kabsch fits: exact recovery, proper rotations only, degenerate sets, far offsets."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from rtcodec.rt.kabsch import apply_rigid, fit_rigid, rigid_errors


def _moved(points, rotations, translations):
    return np.einsum("fij,nj->fni", rotations, points) + translations[:, None, :]


@pytest.mark.parametrize("offset", [0.0, 1e6])
def test_recovers_random_rigid_motion(offset):
    rng = np.random.default_rng(1)
    points = rng.normal(size=(20, 3))
    rotations = Rotation.random(6, random_state=2).as_matrix()
    translations = rng.normal(size=(6, 3)) * 10
    targets = _moved(points, rotations, translations) + offset
    fit = fit_rigid(points + offset, targets)
    np.testing.assert_allclose(fit[0], rotations, atol=1e-9)
    assert rigid_errors(*fit, (points + offset)[None], targets).max() < 1e-8
    np.testing.assert_allclose(apply_rigid(*fit, (points + offset)[None]), targets, atol=1e-8)


def test_weights_ignore_outliers():
    rng = np.random.default_rng(3)
    points = rng.normal(size=(10, 3))
    rotation = Rotation.random(random_state=4).as_matrix()
    targets = points @ rotation.T
    targets[0] += 5.0  # an outlier that weight 0 must ignore
    weights = np.ones(10)
    weights[0] = 0.0
    fit = fit_rigid(points, targets[None], weights)
    np.testing.assert_allclose(fit[0][0], rotation, atol=1e-12)
    assert rigid_errors(*fit, points[None], targets[None])[0, 1:].max() < 1e-12
    unweighted = fit_rigid(points, targets[None])
    assert rigid_errors(*unweighted, points[None], targets[None])[0, 1:].max() > 1e-3


def test_mirrored_targets_never_give_reflections():
    rng = np.random.default_rng(5)
    points = rng.normal(size=(15, 3))
    mirrored = points * np.array([-1.0, 1.0, 1.0])
    rotations, _, _ = fit_rigid(points, mirrored[None])
    assert np.linalg.det(rotations[0]) == pytest.approx(1.0)
    np.testing.assert_allclose(rotations[0] @ rotations[0].T, np.eye(3), atol=1e-12)


@pytest.mark.parametrize(
    "points",
    [
        np.array([[1.0, 2.0, 3.0]]),  # one point
        np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),  # two points
        np.outer(np.arange(6.0), [1.0, 2.0, -1.0]),  # collinear
        np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 3, 0]], dtype=float),  # coplanar
    ],
    ids=["one", "two", "collinear", "coplanar"],
)
def test_degenerate_sets_fit_exactly_with_proper_rotations(points):
    rotations = Rotation.random(4, random_state=6).as_matrix()
    targets = _moved(points, rotations, np.arange(12.0).reshape(4, 3))
    for case in (targets, targets * np.array([1.0, -1.0, 1.0])):  # rigid, and mirrored
        fit = fit_rigid(points, case)
        assert all(np.isfinite(a).all() for a in fit)
        np.testing.assert_allclose(np.linalg.det(fit[0]), 1.0, atol=1e-12)
    fit = fit_rigid(points, targets)
    assert rigid_errors(*fit, points[None], targets).max() < 1e-9  # rigid motion of a degenerate set is exact


def test_zero_weights_give_identity_not_nan():
    fit = fit_rigid(np.ones((4, 3)), np.ones((2, 4, 3)), np.zeros(4))
    np.testing.assert_array_equal(fit[0], np.broadcast_to(np.eye(3), (2, 3, 3)))
    assert all(np.isfinite(a).all() for a in fit)


@given(st.integers(3, 12), st.integers(0, 2**32 - 1))
def test_fit_is_least_squares_optimal(point_count, seed):
    """No nearby proper rigid transform has a smaller sum of squared errors."""
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(point_count, 3))
    targets = points @ Rotation.random(random_state=seed % 1000).as_matrix().T + rng.normal(size=(point_count, 3))
    fit = fit_rigid(points, targets[None])
    best = float((rigid_errors(*fit, points[None], targets[None]) ** 2).sum())
    for _ in range(5):
        nudge = Rotation.from_rotvec(rng.normal(size=3) * 1e-2).as_matrix()
        other = (nudge @ fit[0], fit[1], fit[2] + rng.normal(size=(1, 3)) * 1e-2)
        assert float((rigid_errors(*other, points[None], targets[None]) ** 2).sum()) >= best - 1e-9
