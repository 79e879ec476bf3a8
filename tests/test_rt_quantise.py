"""rt.quantize helpers: rotation vectors kept continuous along a piece's keys."""

from __future__ import annotations

import numpy as np

from rtcodec.rt.basis import rotation_matrices, rotation_vectors
from rtcodec.rt.quantize import _unwrap_rotvecs


def test_unwrap_keeps_each_piece_continuous_across_pi():
    """Two pieces spinning about z (0.5 rad a key, to 3 pi) and x: rotation_vectors folds the angles into
    [0, pi], which jumps by nearly 2 pi; unwrapped, each key is within 0.5 rad of the previous one of its
    piece and is the same rotation."""
    angles = np.arange(0, 3 * np.pi, 0.5)
    spins = [np.outer(angles, [0, 0, 1.0]), np.outer(angles[:9], [1.0, 0, 0])]
    folded = rotation_vectors(rotation_matrices(np.concatenate(spins)))
    offsets = np.array([0, len(spins[0]), len(spins[0]) + len(spins[1])])
    out = _unwrap_rotvecs(folded, offsets)
    np.testing.assert_allclose(rotation_matrices(out), rotation_matrices(folded), atol=1e-12)
    for piece in range(2):
        steps = np.linalg.norm(np.diff(out[offsets[piece] : offsets[piece + 1]], axis=0), axis=1)
        assert steps.max() < 0.5 + 1e-9
    assert np.abs(np.diff(folded[: offsets[1]], axis=0)).max() > 5  # the folded vectors did jump


def test_a_numpy_float32_tolerance_is_taken_as_its_float64_value_without_warnings():
    import warnings

    from rtcodec.rt.quantize import split_budget

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # float32 against MAX_TOL overflowed in the cast
        budget = split_budget(np.float32(0.1), "max", 1.0)
    assert budget == split_budget(float(np.float32(0.1)), "max", 1.0)
    assert type(budget.tol) is float
