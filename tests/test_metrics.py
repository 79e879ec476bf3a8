"""Metrics against values computed by hand on tiny cases."""

import math

import numpy as np
import pytest

from rtcodec import metrics
from rtcodec.errors import InvalidArgumentError

# two frames, two vertices; the approximation moves vertex 1 of frame 0 by (3, 4, 0)
ORIGINAL = np.array([[[0, 0, 0], [1, 0, 0]], [[0, 1, 0], [1, 1, 0]]], dtype=np.float32)
APPROX = ORIGINAL.copy()
APPROX[0, 1] += (3, 4, 0)  # error 5 at (frame 0, vertex 1)
APPROX[1, 0] += (0, 0, 1)  # error 1 at (frame 1, vertex 0)


def test_vertex_errors_and_max():
    np.testing.assert_allclose(metrics.vertex_errors(ORIGINAL, APPROX), [[0, 5], [1, 0]])
    assert metrics.max_error(ORIGINAL, APPROX) == 5.0


def test_frame_rmse_e2_and_rmse():
    # frame 0: sqrt((0 + 25) / 2); frame 1: sqrt((1 + 0) / 2)
    expected = [math.sqrt(12.5), math.sqrt(0.5)]
    np.testing.assert_allclose(metrics.frame_rmse(ORIGINAL, APPROX), expected)
    assert metrics.e2_error(ORIGINAL, APPROX) == pytest.approx(sum(expected) / 2)
    assert metrics.rmse(ORIGINAL, APPROX) == pytest.approx(math.sqrt(26 / 4))


def test_snr_uses_base_frame_diagonal():
    # base frame bbox: (0,0,0)-(1,0,0), diagonal 1; rmse sqrt(6.5)
    assert metrics.snr_db(ORIGINAL, APPROX) == pytest.approx(20 * math.log10(1 / math.sqrt(6.5)))
    assert metrics.snr_db(ORIGINAL, ORIGINAL) == math.inf


def test_kg_error():
    # centroids (0.5,0,0) and (0.5,1,0): every vertex is 0.5 from its centroid; |A-E(A)|_F = sqrt(4 * 0.25) = 1
    # |A - B|_F = sqrt(25 + 1)
    assert metrics.kg_error(ORIGINAL, APPROX) == pytest.approx(100 * math.sqrt(26))


def test_kg_error_undefined_for_points():
    single = np.zeros((3, 1, 3))
    with pytest.raises(InvalidArgumentError):
        metrics.kg_error(single, single)


def test_bpvf_and_shape_mismatch():
    assert metrics.bits_per_vertex_frame(100, 10, 4) == 20.0
    with pytest.raises(InvalidArgumentError, match="differ in shape"):
        metrics.max_error(ORIGINAL, APPROX[:1])
