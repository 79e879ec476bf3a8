"""The packaged sample animation: deterministic, a valid closed mesh, and worth encoding."""

from __future__ import annotations

import hashlib
import io

import numpy as np
import pytest

import rtcodec
from rtcodec.errors import InvalidArgumentError
from rtcodec.samples import sample_animation


def _digest(animation) -> str:
    return hashlib.sha256(animation.vertices.tobytes() + animation.faces.tobytes()).hexdigest()


def test_default_size_and_units():
    animation = sample_animation()
    assert animation.vertices.shape == (120, 96 * 32 + 2, 3)
    assert animation.faces.shape == (2 * 95 * 32 + 2 * 32, 3)
    assert animation.fps == 30.0
    diagonal = np.linalg.norm(np.ptp(animation.vertices[0], axis=0))
    assert 0.9 < diagonal < 1.3


def test_deterministic_across_calls():
    assert _digest(sample_animation(30)) == _digest(sample_animation(30))


@pytest.mark.parametrize("frame_count", [1, 2, 7])
def test_first_frame_is_the_rest_pose_for_any_length(frame_count):
    assert np.array_equal(sample_animation(frame_count).vertices[0], sample_animation(120).vertices[0])


def test_closed_consistently_wound_surface():
    animation = sample_animation(2, ring_count=10, side_count=7)
    faces = animation.faces
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    # every directed edge once, and its reverse once: closed and consistently oriented
    directed = {tuple(e) for e in edges.tolist()}
    assert len(directed) == len(edges)
    assert all((b, a) in directed for a, b in directed)
    rest = animation.vertices[0].astype(np.float64)
    a, b, c = rest[faces[:, 0]], rest[faces[:, 1]], rest[faces[:, 2]]
    normals = np.cross(b - a, c - a)
    assert np.linalg.norm(normals, axis=1).min() > 0  # no degenerate triangle
    # wound outwards: positive signed volume
    assert np.einsum("ij,ij->", a, normals) / 6 > 0


def test_motion_has_holds_bends_and_a_trembling_tip():
    animation = sample_animation()
    vertices = animation.vertices
    z = vertices[0, :, 2]
    upper_arm = z < 0.25
    # frames 0..15 are a hold of the key poses: the upper arm does not move at all
    assert np.array_equal(vertices[0, upper_arm], vertices[15, upper_arm])
    # but it moves later (the shoulder swings)
    assert np.abs(vertices[40, upper_arm] - vertices[0, upper_arm]).max() > 0.01
    # the tip trembles during the holds: not a rigid copy of frame 0 there
    tip = np.arange(vertices.shape[1]) >= vertices.shape[1] - 2 * 32 - 2
    assert np.abs(vertices[5, tip] - vertices[0, tip]).max() > 1e-3


@pytest.mark.slow
def test_encodes_to_several_pieces_small_vertices_and_held_transforms():
    animation = sample_animation(12)
    diagonal = float(np.linalg.norm(np.ptp(animation.vertices[0], axis=0)))
    tol = 0.005 * diagonal
    encoder = rtcodec.encode_to(animation, io.BytesIO(), tol=tol)
    (window,) = encoder.stats.windows
    assert window.piece_count > 1
    assert window.small_vertex_count > 0
    assert window.key_count < window.piece_count * window.frame_count  # some transforms held
    assert encoder.stats.max_error <= tol


def test_rejects_impossible_sizes():
    with pytest.raises(InvalidArgumentError):
        sample_animation(0)
    with pytest.raises(InvalidArgumentError):
        sample_animation(5, side_count=2)
