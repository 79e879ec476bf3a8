"""Decode-side smoothing: hand-checked means, a brute-force reference, and
bit-identical streaming / random access / whole-array results."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from conftest import shared_path
from hypothesis import given
from hypothesis import strategies as st

from rtcodec.errors import InvalidAnimationError, InvalidArgumentError
from rtcodec.rt.smooth import (
    StreamingSmoother,
    ring_mean_matrix,
    smooth_all,
    smooth_frame,
    smooth_iter,
)

# Strip of two triangles:  0 --- 1
#                           \  / |
#                            2 - 3
STRIP_FACES = np.array([[0, 1, 2], [1, 3, 2]], dtype=np.int32)


def stream(frames, base, faces, *, sigma, tau, known_count=True, chunks_seen=None):
    smoother = StreamingSmoother(base, faces, sigma=sigma, tau=tau, frame_count=len(frames) if known_count else None)
    out = []
    for frame in frames:
        got = smoother.push(frame)
        if chunks_seen is not None:
            chunks_seen.append(len(got))
        out.extend(got)
    out.extend(smoother.finish())
    return out


def brute_force(frames, base, faces, sigma, tau):
    """The definition, literally: BFS rings, then a mean over (frame, vertex) pairs."""
    frames = np.asarray(frames, dtype=np.float64)
    frame_count, vertex_count, _ = frames.shape
    neighbours = [set() for _ in range(vertex_count)]
    for face in faces:
        for a in face:
            for b in face:
                if a != b:
                    neighbours[a].add(b)
    rings = []
    for j in range(vertex_count):
        ring, frontier = {j}, {j}
        for _ in range(sigma):
            frontier = {n for v in frontier for n in neighbours[v]} - ring
            ring |= frontier
        rings.append(sorted(ring))
    disp = frames - np.asarray(base, dtype=np.float64)
    out = np.empty_like(disp)
    for i in range(frame_count):
        window = list(range(max(0, i - tau), min(frame_count, i + tau + 1)))
        for j in range(vertex_count):
            out[i, j] = disp[np.ix_(window, rings[j])].reshape(-1, 3).mean(axis=0)
    return out + base


def test_ring_mean_matrix_strip_by_hand():
    ring = ring_mean_matrix(STRIP_FACES, 4, 1).toarray()
    # rings: 0 -> {0,1,2}; 1 -> {0,1,2,3}; 2 -> {0,1,2,3}; 3 -> {1,2,3}
    expected = np.array(
        [
            [1 / 3, 1 / 3, 1 / 3, 0],
            [1 / 4, 1 / 4, 1 / 4, 1 / 4],
            [1 / 4, 1 / 4, 1 / 4, 1 / 4],
            [0, 1 / 3, 1 / 3, 1 / 3],
        ]
    )
    np.testing.assert_allclose(ring, expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(ring_mean_matrix(STRIP_FACES, 4, 2).toarray(), np.full((4, 4), 0.25))
    np.testing.assert_array_equal(ring_mean_matrix(STRIP_FACES, 4, 0).toarray(), np.eye(4))


def test_ring_mean_matrix_isolated_degenerate_and_non_manifold():
    # vertex 5 is in no face; face [0, 0, 1] is degenerate; edge 0-1 is shared by three faces
    faces = np.array([[0, 1, 2], [0, 1, 3], [1, 0, 4], [0, 0, 1], [0, 1, 2]])
    ring = ring_mean_matrix(faces, 6, 1).toarray()
    assert ring[5].tolist() == [0, 0, 0, 0, 0, 1.0]
    np.testing.assert_allclose(ring[0], np.full(5, 0.2).tolist() + [0])  # 0 touches 1..4
    np.testing.assert_allclose(ring[2], [1 / 3, 1 / 3, 1 / 3, 0, 0, 0])  # duplicates merged
    np.testing.assert_allclose(ring_mean_matrix(faces, 6, 5).toarray()[2], np.full(5, 0.2).tolist() + [0])
    np.testing.assert_array_equal(ring_mean_matrix(np.zeros((0, 3), int), 3, 2).toarray(), np.eye(3))


def test_strip_sigma_1_by_hand():
    base = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=np.float32)
    disp = np.array([[1, 0, 0], [0, 2, 0], [0, 0, 4], [8, 0, 0]], dtype=np.float64)
    expected = base + np.array(
        [
            [1 / 3, 2 / 3, 4 / 3],  # ring {0,1,2}
            [9 / 4, 2 / 4, 4 / 4],  # ring {0,1,2,3}
            [9 / 4, 2 / 4, 4 / 4],
            [8 / 3, 2 / 3, 4 / 3],  # ring {1,2,3}
        ]
    )
    frames = (base + disp)[None]
    (streamed,) = stream(frames, base, STRIP_FACES, sigma=1, tau=0)
    np.testing.assert_allclose(streamed, expected, rtol=1e-6)
    np.testing.assert_array_equal(smooth_all(frames, base, STRIP_FACES, sigma=1, tau=0)[0], streamed)


@pytest.mark.parametrize("known_count", [True, False])
def test_tau_1_on_3_frames_shrinks_at_both_ends(known_count):
    base = np.zeros((4, 3), dtype=np.float32)
    frames = np.zeros((3, 4, 3), dtype=np.float32)
    frames[:, :, 0] = np.array([1.0, 2.0, 6.0])[:, None]
    frames[:, 2, 1] = [3.0, 0.0, 9.0]  # another vertex, another axis
    expected_x = [(1 + 2) / 2, (1 + 2 + 6) / 3, (2 + 6) / 2]
    expected_y2 = [(3 + 0) / 2, (3 + 0 + 9) / 3, (0 + 9) / 2]
    seen = []
    out = stream(frames, base, STRIP_FACES, sigma=0, tau=1, known_count=known_count, chunks_seen=seen)
    assert seen == ([0, 1, 2] if known_count else [0, 1, 1])  # the tail comes with the last push
    for i, frame in enumerate(out):
        np.testing.assert_allclose(frame[:, 0], expected_x[i])
        np.testing.assert_allclose(frame[2, 1], expected_y2[i])
        np.testing.assert_allclose(frame[[0, 1, 3], 1], 0)
        np.testing.assert_array_equal(frame, smooth_frame(frames.__getitem__, i, 3, base, None, 1))


def random_mesh(draw, vertex_count):
    face_count = draw(st.integers(0, 2 * vertex_count))
    index = st.integers(0, vertex_count - 1)
    faces = draw(st.lists(st.tuples(index, index, index), min_size=face_count, max_size=face_count))
    return np.array(faces, dtype=np.int32).reshape(-1, 3)


@st.composite
def smoothing_cases(draw):
    vertex_count = draw(st.integers(1, 9))
    faces = random_mesh(draw, vertex_count)
    frame_count = draw(st.integers(1, 17))
    sigma = draw(st.integers(0, 3))
    tau = draw(st.integers(0, 5))
    dtype = draw(st.sampled_from([np.float32, np.float64]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    base = rng.normal(size=(vertex_count, 3)).astype(np.float32) * 10
    frames = (base + rng.normal(size=(frame_count, vertex_count, 3))).astype(dtype)
    return frames, base, faces, sigma, tau


@given(smoothing_cases(), st.booleans())
def test_streaming_random_access_and_whole_array_agree(case, known_count):
    frames, base, faces, sigma, tau = case
    frame_count = frames.shape[0]
    whole = smooth_all(frames, base, faces, sigma=sigma, tau=tau)
    assert whole.dtype == np.float32 and whole.shape == frames.shape
    np.testing.assert_allclose(whole, brute_force(frames, base, faces, sigma, tau), rtol=0, atol=1e-5)

    seen = []
    streamed = stream(frames, base, faces, sigma=sigma, tau=tau, known_count=known_count, chunks_seen=seen)
    # a look-ahead of exactly tau frames; with a known count the last push flushes the tail
    expected_seen = [int(k >= tau) for k in range(frame_count)]
    if known_count:
        expected_seen[-1] = frame_count - sum(expected_seen[:-1])
    assert seen == expected_seen
    assert len(streamed) == frame_count
    np.testing.assert_array_equal(np.stack(streamed), whole)
    assert all(f.dtype == np.float32 and f.shape == frames.shape[1:] for f in streamed)

    ring = ring_mean_matrix(faces, base.shape[0], sigma)
    for index in range(frame_count):
        reads = []

        def get_frame(k, reads=reads):
            reads.append(k)
            return frames[k]

        got = smooth_frame(get_frame, index, frame_count, base, ring, tau)
        assert reads == list(range(max(0, index - tau), min(frame_count, index + tau + 1)))
        np.testing.assert_array_equal(got, streamed[index])


@given(smoothing_cases())
def test_sigma_0_tau_0_is_identity(case):
    frames, base, faces, _, _ = case
    expected = frames.astype(np.float32)
    np.testing.assert_array_equal(np.stack(stream(frames, base, faces, sigma=0, tau=0)), expected)
    np.testing.assert_array_equal(smooth_all(frames, base, faces, sigma=0, tau=0), expected)
    identity = ring_mean_matrix(faces, base.shape[0], 0)
    for index in range(frames.shape[0]):
        np.testing.assert_array_equal(
            smooth_frame(frames.__getitem__, index, frames.shape[0], base, identity, 0), expected[index]
        )


def test_smooth_iter_matches_smooth_all():
    rng = np.random.default_rng(1)
    base = rng.normal(size=(4, 3))
    frames = base + rng.normal(size=(11, 4, 3))
    got = np.stack(list(smooth_iter(iter(frames), base, STRIP_FACES, sigma=1, tau=2)))
    np.testing.assert_array_equal(got, smooth_all(frames, base, STRIP_FACES, sigma=1, tau=2))


@pytest.mark.parametrize("tau", [0, 1, 3, 7])
def test_memory_is_bounded_by_the_window(tau):
    rng = np.random.default_rng(tau)
    vertex_count = 500
    base = rng.normal(size=(vertex_count, 3))
    faces = np.stack([np.arange(vertex_count - 2) + k for k in range(3)], axis=1)
    frame = (base + 0.1).astype(np.float32)  # decoded frames are float32: so is the state
    smoother = StreamingSmoother(base, faces, sigma=1, tau=tau, frame_count=None)
    assert smoother.buffered_frame_count == 2 * tau + 1
    assert smoother._slots.shape == (2 * tau + 1, vertex_count, 3)  # the only per-frame buffer
    assert smoother._slots.dtype == np.float32
    tracemalloc.start()
    try:
        for _ in range(20):
            smoother.push(frame)
        settled, _ = tracemalloc.get_traced_memory()
        for _ in range(200):
            smoother.push(frame)
        later, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert later - settled < vertex_count * 3 * 8  # less than one more frame of float64
    assert smoother.buffered_frame_count == 2 * tau + 1 and smoother._slots.dtype == np.float32
    assert len(smoother.finish()) == tau


def test_float64_frames_are_kept_in_float64():
    """A frame that float32 cannot hold exactly turns the state to float64, frames held so far included."""
    rng = np.random.default_rng(5)
    base = rng.normal(size=(4, 3))
    frames = base + rng.normal(size=(6, 4, 3))
    mixed = [f.astype(np.float32) if k < 3 else f for k, f in enumerate(frames)]
    smoother = StreamingSmoother(base, STRIP_FACES, sigma=1, tau=2, frame_count=None)
    out = []
    for k, frame in enumerate(mixed):
        out.extend(smoother.push(frame))
        assert smoother._slots.dtype == (np.float32 if k < 3 else np.float64)
    out.extend(smoother.finish())
    np.testing.assert_array_equal(np.stack(out), smooth_all(np.stack(mixed), base, STRIP_FACES, sigma=1, tau=2))
    for index in range(6):
        np.testing.assert_array_equal(
            out[index], smooth_frame(mixed.__getitem__, index, 6, base, ring_mean_matrix(STRIP_FACES, 4, 1), 2)
        )


def test_chicken_streaming_matches_cumsum_formula():
    data = np.load(shared_path("anim", "chicken-crossing", "chickenCrossing.npz"))
    frames, faces = data["vertices"][:60], data["faces"]
    base = frames[0]
    sigma, tau = 1, 3
    streamed = np.stack(stream(frames, base, faces, sigma=sigma, tau=tau, known_count=False))
    np.testing.assert_array_equal(streamed, smooth_all(frames, base, faces, sigma=sigma, tau=tau))
    # independent temporal mean: difference of a cumulative sum
    ring = ring_mean_matrix(faces, base.shape[0], sigma)
    spatial = np.stack([ring @ (f.astype(np.float64) - base) for f in frames])
    cumulative = np.concatenate([np.zeros((1,) + spatial.shape[1:]), np.cumsum(spatial, axis=0)])
    index = np.arange(len(frames))
    lo, hi = np.maximum(0, index - tau), np.minimum(len(frames) - 1, index + tau)
    expected = base + (cumulative[hi + 1] - cumulative[lo]) / (hi - lo + 1)[:, None, None]
    scale = float(np.abs(frames).max())
    np.testing.assert_allclose(streamed, expected, rtol=0, atol=1e-6 * scale)
    for index in (0, 2, 3, 30, 56, 57, 59):
        got = smooth_frame(frames.__getitem__, index, len(frames), base, ring, tau)
        np.testing.assert_array_equal(got, streamed[index])


def test_errors():
    base = np.zeros((4, 3))
    with pytest.raises(InvalidArgumentError, match="sigma"):
        StreamingSmoother(base, STRIP_FACES, sigma=-1, tau=0, frame_count=None)
    with pytest.raises(InvalidArgumentError, match="tau"):
        StreamingSmoother(base, STRIP_FACES, sigma=1, tau=1.5, frame_count=None)
    with pytest.raises(InvalidArgumentError, match="base mesh"):
        StreamingSmoother(np.zeros((4, 2)), STRIP_FACES, sigma=1, tau=0, frame_count=None)
    with pytest.raises(InvalidAnimationError, match="out of range"):
        StreamingSmoother(np.zeros((2, 3)), STRIP_FACES, sigma=1, tau=0, frame_count=None)

    smoother = StreamingSmoother(base, STRIP_FACES, sigma=1, tau=1, frame_count=2)
    with pytest.raises(InvalidArgumentError, match="frame 0 has the wrong shape"):
        smoother.push(np.zeros((3, 3)))
    smoother.push(base)
    with pytest.raises(InvalidArgumentError, match="stream ended early"):
        smoother.finish()
    assert len(smoother.push(base)) == 2
    with pytest.raises(InvalidArgumentError, match="too many frames"):
        smoother.push(base)
    assert smoother.finish() == [] and smoother.finish() == []
    with pytest.raises(InvalidArgumentError, match="push after finish"):
        smoother.push(base)

    with pytest.raises(InvalidArgumentError, match="index out of range"):
        smooth_frame(lambda k: base, 3, 3, base, None, 1)
    with pytest.raises(InvalidArgumentError, match="ring must be"):
        smooth_frame(lambda k: base, 0, 3, base, np.eye(4), 1)
    with pytest.raises(InvalidArgumentError, match="too large"):
        ring_mean_matrix(STRIP_FACES, 4, 2, max_entry_count=10)
    with pytest.raises(InvalidArgumentError, match="frames have the wrong shape"):
        smooth_all(np.zeros((2, 5, 3)), base, STRIP_FACES, sigma=1, tau=1)
