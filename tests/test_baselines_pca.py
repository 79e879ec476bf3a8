"""PCA baseline: near-exact round trip on low-rank motion, error falls with components, bad bytes refused."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from baselines import pca

from rtcodec.errors import InvalidArgumentError, RtbFormatError
from rtcodec.metrics import kg_error, max_error


def low_rank_animation(rank: int = 3, frame_count: int = 30, vertex_count: int = 200, seed: int = 0) -> np.ndarray:
    """A rigidly tumbling, translating shape plus ``rank`` deformation modes."""
    rng = np.random.default_rng(seed)
    base = rng.normal(size=(vertex_count, 3))
    modes = rng.normal(size=(rank, vertex_count, 3)) * 0.2
    time = np.linspace(0, 1, frame_count)
    weights = np.stack([np.sin((k + 1) * 2 * np.pi * time) for k in range(rank)], axis=1)
    shapes = base + np.einsum("fk,kvi->fvi", weights, modes)
    angle = 0.8 * time
    cos, sin = np.cos(angle), np.sin(angle)
    rotations = np.zeros((frame_count, 3, 3))
    rotations[:, 0, 0], rotations[:, 0, 1], rotations[:, 1, 0], rotations[:, 1, 1] = cos, -sin, sin, cos
    rotations[:, 2, 2] = 1
    moved = np.einsum("fij,fvj->fvi", rotations, shapes) + (5 * time)[:, None, None] * np.array([1.0, 0.5, 0.0])
    return moved.astype(np.float32)


@pytest.mark.parametrize("motion", pca.MOTION_MODES)
def test_round_trip_near_exact_with_enough_components(motion):
    frames = low_rank_animation()
    # 3 deformation modes x a rotation about z: rank <= 12 whatever the motion removal
    data = pca.encode(frames, components=12, step=1e-5, motion=motion)
    decoded = pca.decode(data)
    assert decoded.shape == frames.shape and decoded.dtype == np.float32
    assert max_error(frames, decoded) < 1e-3


def test_error_decreases_with_components():
    frames = low_rank_animation(rank=8, seed=1)
    fitted = pca.fit(frames, motion="rigid")
    errors = [kg_error(frames, pca.decode(pca.encode_fit(fitted, components=k))) for k in (1, 2, 4, 8)]
    assert all(later < earlier for earlier, later in itertools.pairwise(errors)), errors
    assert errors[-1] < 0.05 * errors[0]


def test_coarser_step_gives_fewer_bytes_and_more_error():
    frames = low_rank_animation(rank=4, seed=2)
    fitted = pca.fit(frames, motion="affine")
    fine, coarse = (pca.encode_fit(fitted, components=4, step=s) for s in (1e-4, 1e-2))
    assert len(coarse) < len(fine)
    assert kg_error(frames, pca.decode(coarse)) > kg_error(frames, pca.decode(fine))


def test_rigid_removal_beats_none_on_tumbling_shape():
    frames = low_rank_animation(rank=2, seed=3)
    errors = {m: kg_error(frames, pca.decode(pca.encode(frames, components=2, motion=m))) for m in ("none", "rigid")}
    assert errors["rigid"] < 0.5 * errors["none"], errors


def test_bad_arguments_and_bytes_raise_project_errors():
    frames = low_rank_animation()
    with pytest.raises(InvalidArgumentError):
        pca.encode(frames, components=2, motion="spin")
    with pytest.raises(InvalidArgumentError):
        pca.encode(frames, components=10**6)
    data = pca.encode(frames, components=3)
    with pytest.raises(RtbFormatError):
        pca.decode(data[:-1])
    with pytest.raises(RtbFormatError):
        pca.decode(data + b"\x00")
    with pytest.raises(RtbFormatError):
        pca.decode(b"XXXX" + data[4:])


def test_mesh_prediction_is_lossless_and_needs_the_faces():
    frames = low_rank_animation(vertex_count=60)
    # a strip of triangles over the vertex order: a connected mesh graph
    faces = np.array([[i, i + 1, i + 2] for i in range(58)], dtype=np.int32)
    fitted_plain = pca.fit(frames, motion="rigid")
    fitted_mesh = pca.fit(frames, motion="rigid", faces=faces)
    step = 1e-3
    plain = pca.decode(pca.encode_fit(fitted_plain, components=6, step=step))
    meshed_data = pca.encode_fit(fitted_mesh, components=6, step=step)
    assert np.array_equal(pca.decode(meshed_data, faces=faces), plain)  # prediction is lossless
    with pytest.raises(InvalidArgumentError):
        pca.decode(meshed_data)
