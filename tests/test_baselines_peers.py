"""Each peer wrapper round-trips a tiny animation within its stated error (skipped without its package)."""

from __future__ import annotations

import numpy as np
import pytest
from baselines import dembones, draco, framewise, meshopt

from rtcodec.errors import RtbFormatError
from rtcodec.metrics import max_error


def tiny_animation(frame_count: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """A bent 6 x 6 grid sheet (36 vertices, 50 triangles) waving over time."""
    side = 6
    u, v = np.meshgrid(np.linspace(0, 1, side), np.linspace(0, 1, side), indexing="ij")
    grid = np.stack([u.ravel(), v.ravel(), np.zeros(side * side)], axis=1)
    index = np.arange(side * side).reshape(side, side)
    quads = np.stack(
        [index[:-1, :-1].ravel(), index[1:, :-1].ravel(), index[1:, 1:].ravel(), index[:-1, 1:].ravel()], axis=1
    )
    faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]).astype(np.int32)
    frames = []
    for t in np.linspace(0, 1, frame_count):
        frame = grid.copy()
        frame[:, 2] = 0.3 * np.sin(3 * frame[:, 0] + 2 * np.pi * t)
        frames.append(frame + [t, 0, 0])
    return np.asarray(frames, dtype=np.float32), faces


def test_raw_round_trip_is_exact():
    frames, _ = tiny_animation()
    assert np.array_equal(framewise.decode_raw(framewise.encode_raw(frames)), frames)


@pytest.mark.parametrize("bits", [4, 10, 16])
def test_quantised_error_within_half_a_cell(bits):
    frames, _ = tiny_animation()
    decoded = framewise.decode_quantised(framewise.encode_quantised(frames, bits=bits))
    span = np.ptp(frames.reshape(-1, 3), axis=0)
    half_cell = span / (2 * ((1 << bits) - 1))
    assert np.all(np.abs(decoded - frames) <= half_cell + 1e-6)
    assert max_error(frames, decoded) > 0


def test_framewise_rejects_truncation():
    frames, _ = tiny_animation()
    with pytest.raises(RtbFormatError):
        framewise.decode_quantised(framewise.encode_quantised(frames)[:-3])


@pytest.mark.skipif(not meshopt.available(), reason="meshoptimizer not installed")
@pytest.mark.parametrize("step", [1e-2, 1e-4])
def test_meshopt_error_within_half_a_step(step):
    frames, _ = tiny_animation()
    decoded = meshopt.decode(meshopt.encode(frames, step=step))
    assert decoded.shape == frames.shape
    assert np.abs(decoded - frames).max() <= step / 2 * 1.0001 + 1e-6


@pytest.mark.skipif(not draco.available(), reason="DracoPy not installed")
def test_draco_restores_vertex_order():
    frames, faces = tiny_animation()
    bits = 12
    decoded = draco.decode(draco.encode(frames, faces, quantization_bits=bits))
    cell = np.ptp(frames[0], axis=0).max() / ((1 << bits) - 1)
    assert decoded.shape == frames.shape
    assert max_error(frames, decoded) <= cell  # within Draco's own bound: vertex order restored


def test_draco_index_packing_round_trips():
    indices = np.array([0, 5, 99, 64, 1])
    data = draco.pack_indices(indices, 100)
    assert len(data) == (5 * 7 + 7) // 8
    assert np.array_equal(draco.unpack_indices(data, 5, 100), indices)


@pytest.mark.skipif(not dembones.available(), reason="py-dem-bones not installed")
def test_dembones_round_trip_follows_its_solution():
    frames, faces = tiny_animation()
    weights, transforms = dembones.solve(frames, faces, bones=2, iterations=5)
    rest = np.concatenate([frames[0], np.ones((len(frames[0]), 1))], axis=1).astype(np.float64)
    solution = np.einsum("bv,fbvr->fvr", weights, np.einsum("fbrc,vc->fbvr", transforms[:, :, :3, :], rest))
    decoded = dembones.decode(
        dembones.encode_solution(frames, weights, transforms, step=1e-4, weight_bits=14, faces=faces), faces=faces
    )
    assert decoded.shape == frames.shape
    # the codec adds only quantisation error to Dem Bones' own fit
    assert max_error(solution, decoded) < 2e-3
