"""Batched frame decoding (WindowDecoder.iter_frames works out a block of frames per sparse product):
every block size gives the frames of the frame-by-frame decode bit for bit, at RTTB block borders,
window borders and the end, with and without small vertices, held and linear keys, smoothed or not."""

from __future__ import annotations

import io

import numpy as np
import pytest
from synthetic import rigid_bodies

import rtcodec
from rtcodec.format.chunks import LabelRecord, TransformTable
from rtcodec.format.constants import KEYS_HELD, KEYS_LINEAR, TAG_RTTB
from rtcodec.format.framing import build_chunk, parse_chunk
from rtcodec.stream import table_choice
from rtcodec.stream import window as window_module
from rtcodec.stream.window import WindowDecoder

BLOCK_SIZES = [1, 2, 3, 7, 16, 32]


def _decode_with_block(monkeypatch, block_frames: int, data: bytes, **options) -> np.ndarray:
    monkeypatch.setattr(window_module, "_BLOCK_FRAMES", block_frames)
    return rtcodec.decode(data, **options).vertices


def _same_bits(a: np.ndarray, b: np.ndarray) -> None:
    assert a.dtype == b.dtype == np.float32 and a.shape == b.shape
    np.testing.assert_array_equal(a.view(np.uint32), b.view(np.uint32))


@pytest.fixture(scope="module")
def several_blocks():
    """45 frames in windows of 20 (RTTB blocks of 16: borders inside a window and at windows'),
    noise so that keys change and some vertices are small."""
    mp = pytest.MonkeyPatch()
    mp.setattr(table_choice, "BLOCK_KEY_BUDGET", 1)
    try:
        animation = rigid_bodies(3, 45, noise=0.01, seed=7)
        data = rtcodec.encode(animation, tol=0.03, window=20, mesh_codec="raw")
    finally:
        mp.undo()
    windows = rtcodec.inspect(data)["windows"]
    assert len(windows) >= 2 and any(w["small_vertices"] for w in windows)
    return data


@pytest.mark.parametrize("block_frames", BLOCK_SIZES[1:])
def test_every_block_size_gives_the_frame_by_frame_frames(monkeypatch, several_blocks, block_frames):
    reference = _decode_with_block(monkeypatch, 1, several_blocks, smooth=False)
    _same_bits(_decode_with_block(monkeypatch, block_frames, several_blocks, smooth=False), reference)


@pytest.mark.parametrize("block_frames", [1, 3, 16])
def test_smoothing_across_windows_is_the_same_with_blocks(monkeypatch, several_blocks, block_frames):
    reference = _decode_with_block(monkeypatch, 1, several_blocks, smooth=True, sigma=1, tau=3)
    _same_bits(_decode_with_block(monkeypatch, block_frames, several_blocks, smooth=True, sigma=1, tau=3), reference)


def test_blocks_stream_as_random_access_does(monkeypatch, several_blocks):
    monkeypatch.setattr(window_module, "_BLOCK_FRAMES", 7)
    with rtcodec.open(io.BytesIO(several_blocks), smooth=False) as reader:
        streamed = np.stack(list(reader))
        for i in np.random.default_rng(1).permutation(len(reader)):
            _same_bits(reader.frame(int(i)), streamed[i])


def test_block_bytes_bound_the_block(monkeypatch):
    base = np.zeros((1000, 3))
    label = LabelRecord(0, 4, np.zeros(1000, dtype=np.int32), 1)
    table = TransformTable(
        1.0,
        np.array([1e-3]),
        np.zeros((1, 3), bool),
        np.zeros((1, 3), dtype=np.int64),
        np.zeros((1, 3), dtype=np.int64),
        1,
        16,
    )
    window = WindowDecoder(label, parse_chunk(build_chunk(TAG_RTTB, table.to_payload(), critical=True)), None, base)
    assert window._block_size() == min(window_module._BLOCK_FRAMES, window_module._BLOCK_BYTES // 24000)
    monkeypatch.setattr(window_module, "_BLOCK_BYTES", 1)
    assert window._block_size() == 1  # at least one frame


@pytest.mark.parametrize("interpolation", [KEYS_HELD, KEYS_LINEAR])
def test_window_blocks_with_held_and_linear_keys(monkeypatch, interpolation):
    """Two pieces, keys in RTTB blocks of 3 frames over 11 frames: every block size, up to more than the window."""
    base = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [3, 0, 1], [4, 0, 1], [3, 1, 2]])
    labels = np.array([0, 0, 0, 1, 1, 1], dtype=np.int32)
    frame_count = 11
    mask = np.zeros((2, frame_count - 1), dtype=bool)
    mask[0, [1, 3, 4, 6, 8]] = True
    mask[1, [2, 5, 7, 9]] = True
    rng = np.random.default_rng(3)
    keys = 2 + int(mask.sum())
    table = TransformTable(
        1e-2,
        np.array([1e-3, 2e-3]),
        mask,
        rng.integers(-2000, 2000, size=(keys, 3)),
        rng.integers(-500, 500, size=(keys, 3)),
        2,
        3,
        key_interpolation=interpolation,
    )
    chunk = parse_chunk(build_chunk(TAG_RTTB, table.to_payload(), critical=True))

    def frames(block_frames):
        monkeypatch.setattr(window_module, "_BLOCK_FRAMES", block_frames)
        return np.stack(list(WindowDecoder(LabelRecord(0, frame_count, labels, 2), chunk, None, base).iter_frames()))

    reference = frames(1)
    window = WindowDecoder(LabelRecord(0, frame_count, labels, 2), chunk, None, base)
    for index in range(frame_count):
        _same_bits(window.frame(index), reference[index])
    for block_frames in BLOCK_SIZES[1:]:
        _same_bits(frames(block_frames), reference)


def test_a_frame_that_is_not_finite_is_raised_after_the_frames_before_it(monkeypatch):
    """A huge translation in the middle of a block: the frames before it come out, then the error."""
    from rtcodec.errors import CorruptDataError

    base = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    mask = np.zeros((1, 5), dtype=bool)
    mask[0, 2] = True  # a key at frame 3
    translations = np.array([[0, 0, 0], [2**60, 0, 0]])
    table = TransformTable(1e30, np.array([1e-3]), mask, np.zeros((2, 3), dtype=np.int64), translations, 1, 16)
    chunk = parse_chunk(build_chunk(TAG_RTTB, table.to_payload(), critical=True))
    monkeypatch.setattr(window_module, "_BLOCK_FRAMES", 32)
    got = []
    with pytest.raises(CorruptDataError, match="not finite"):
        for frame in WindowDecoder(LabelRecord(0, 6, np.zeros(3, dtype=np.int32), 1), chunk, None, base).iter_frames():
            got.append(frame)
    assert len(got) == 3


@pytest.mark.parametrize("tol, order, coding", [(0.03, "canonical", 3), (0, "input", 1)])
def test_every_decoding_path_gives_the_same_frames(monkeypatch, tol, order, coding):
    """Streamed in blocks or frame by frame, and random access in shuffled order, smoothed or not, for
    either vertex order and for graph-coded and exact (lossless) small vertices: bit for bit."""
    data = rtcodec.encode(rigid_bodies(3, 30, noise=0.01, seed=5), tol=tol, window=16, order=order)
    assert {w["small_coding"] for w in rtcodec.inspect(data)["windows"]} == {coding}
    order_of_access = np.random.default_rng(2).permutation(30)
    for smooth in (False, True):
        reference = _decode_with_block(monkeypatch, 1, data, smooth=smooth, sigma=1, tau=3)
        _same_bits(_decode_with_block(monkeypatch, 8, data, smooth=smooth, sigma=1, tau=3), reference)
        with rtcodec.open(io.BytesIO(data), smooth=smooth, sigma=1, tau=3) as reader:
            _same_bits(np.stack(list(reader)), reference)
            for i in order_of_access:
                _same_bits(reader.frame(int(i)), reference[i])
