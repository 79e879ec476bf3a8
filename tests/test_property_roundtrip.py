"""Property tests: encode/decode meets the tolerance, and streaming decode equals one-shot.

Random small animations: a few pieces moving rigidly (random rotation and translation per frame)
plus per-vertex noise, 3 to 40 vertices, 1 to 12 frames, random faces (possibly none),
random tolerance (0 included: lossless), window and mesh codec. The quick profile of
tests/conftest.py runs 25 examples; ``HYPOTHESIS_PROFILE=long`` runs 1000.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import rtcodec
from rtcodec.metrics import e2_error, max_error


def _rotation(rotvec: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(rotvec))
    if angle == 0:
        return np.eye(3)
    k = rotvec / angle
    cross = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * cross + (1 - np.cos(angle)) * cross @ cross


@st.composite
def animations(draw) -> rtcodec.Animation:
    vertex_count = draw(st.integers(3, 40))
    frame_count = draw(st.integers(1, 12))
    piece_count = draw(st.integers(1, 4))
    scale = draw(st.sampled_from([1e-2, 1.0, 100.0]))
    noise = draw(st.sampled_from([0.0, 1e-4, 1e-2, 0.2]))
    face_count = draw(st.integers(0, 2 * vertex_count))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    base = rng.normal(size=(vertex_count, 3)) * scale
    labels = rng.integers(0, piece_count, size=vertex_count)
    frames = np.empty((frame_count, vertex_count, 3))
    for p in range(piece_count):
        members = labels == p
        centre = base[members].mean(axis=0) if members.any() else np.zeros(3)
        spin, drift = rng.normal(size=3) * 0.2, rng.normal(size=3) * 0.05 * scale
        for f in range(frame_count):
            moved = (base[members] - centre) @ _rotation(spin * f).T + centre + drift * f
            frames[f, members] = moved
    frames += rng.normal(size=frames.shape) * noise * scale
    faces = rng.integers(0, vertex_count, size=(face_count, 3)).astype(np.int32)
    return rtcodec.Animation(frames.astype(np.float32), faces, fps=30.0)


@st.composite
def encode_options(draw, animation: rtcodec.Animation) -> dict:
    extent = float(np.ptp(animation.vertices.reshape(-1, 3), axis=0).max()) or 1.0
    tol = draw(st.sampled_from([0.0, 1e-4, 1e-3, 1e-2, 5e-2])) * extent
    window = draw(st.one_of(st.none(), st.integers(1, max(1, animation.frame_count))))
    return {
        "tol": tol,
        "metric": draw(st.sampled_from(["max", "l2"])),
        "window": window,
        "mesh_codec": draw(st.sampled_from(["raw", "valence"])),
    }


@pytest.mark.slow
@given(st.data())
def test_decoded_error_is_within_tolerance(data):
    animation = data.draw(animations())
    options = data.draw(encode_options(animation))
    stream = rtcodec.encode(animation, **options)
    decoded = rtcodec.decode(stream, smooth=False)
    assert decoded.vertices.shape == animation.vertices.shape
    original = animation.vertices
    if options["mesh_codec"] == "raw":
        np.testing.assert_array_equal(decoded.faces, animation.faces)
    if options["tol"] == 0:
        np.testing.assert_array_equal(decoded.vertices, original)
    elif options["metric"] == "max":
        assert max_error(original, decoded.vertices) <= options["tol"]
    else:
        # spec 5: per window, the mean over frames of the per-frame RMSE is within tol
        window = options["window"] or animation.frame_count
        for first in range(0, animation.frame_count, window):
            part = slice(first, first + window)
            assert e2_error(original[part], decoded.vertices[part]) <= options["tol"]


@pytest.mark.slow
@given(st.data())
def test_streaming_equals_one_shot_for_random_splits(data):
    animation = data.draw(animations())
    options = data.draw(encode_options(animation))
    stream = rtcodec.encode(animation, **options)
    smooth = data.draw(st.booleans())
    expected = rtcodec.decode(stream, smooth=smooth).vertices
    cuts = sorted(data.draw(st.sets(st.integers(1, len(stream) - 1), max_size=20)))
    decoder = rtcodec.Decoder(smooth=smooth)
    frames, start = [], 0
    for cut in cuts + [len(stream)]:
        decoder.feed(stream[start:cut])
        start = cut
        frames.extend(decoder)
    decoder.close()
    frames.extend(decoder)
    np.testing.assert_array_equal(np.stack(frames), expected)
