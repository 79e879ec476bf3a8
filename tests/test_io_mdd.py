"""MDD point caches: big-endian layout, fps from times, round trip, streaming, size checks."""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from rtcodec.errors import InputFileError, InvalidAnimationError
from rtcodec.io import open_frames, read_animation, write_animation
from rtcodec.model import Animation

FACES = np.array([[0, 1, 2], [1, 3, 2]])


def mdd_bytes(frames: np.ndarray, times: np.ndarray) -> bytes:
    return struct.pack(">ii", *frames.shape[:2]) + np.asarray(times, ">f4").tobytes() + frames.astype(">f4").tobytes()


def test_layout_is_big_endian_and_fps_comes_from_times(tmp_path: Path) -> None:
    frames = np.arange(3 * 4 * 3, dtype=np.float32).reshape(3, 4, 3)
    path = tmp_path / "a.mdd"
    path.write_bytes(mdd_bytes(frames, np.array([0, 1, 2]) / 24.0))
    animation = read_animation(path, mesh=FACES)
    assert animation.vertices.tobytes() == frames.tobytes()
    assert animation.fps == 24.0
    path.write_bytes(mdd_bytes(frames, [0.0, 0.1, 0.5]))
    source = open_frames(path, mesh=FACES)
    assert source.fps == 30.0 and "not uniform" in source.metadata["notes"][0]


class Unsized:
    """A frame source that does not know its length up front."""

    def __init__(self, frames: np.ndarray) -> None:
        self.data = frames
        self.faces = FACES
        self.vertex_count = frames.shape[1]
        self.frame_count = None
        self.fps = 25.0

    def __iter__(self) -> Iterator[np.ndarray]:
        return iter(self.data)


def test_round_trip_is_bit_exact_with_and_without_known_count(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    vertices = (rng.standard_normal((6, 4, 3)) * 1e-3).astype(np.float32)
    write_animation(tmp_path / "a.mdd", Animation(vertices, FACES, fps=25))
    write_animation(tmp_path / "b.mdd", Unsized(vertices))
    assert (tmp_path / "a.mdd").read_bytes() == (tmp_path / "b.mdd").read_bytes()
    back = read_animation(tmp_path / "a.mdd", mesh=FACES)
    assert back.vertices.tobytes() == vertices.tobytes()
    assert back.fps == 25.0


def test_truncation_is_reported_with_sizes(tmp_path: Path) -> None:
    data = mdd_bytes(np.zeros((2, 4, 3), np.float32), [0.0, 1 / 30])
    path = tmp_path / "cut.mdd"
    path.write_bytes(data[:6])
    with pytest.raises(
        InputFileError,
        match=r"MDD header is truncated: expected 8 bytes, "
        r"found 6 bytes.*cut\.mdd",
    ):
        open_frames(path, mesh=FACES)
    path.write_bytes(data[:12])
    with pytest.raises(
        InputFileError,
        match=r"MDD file is truncated \(2 frames of 4 points\): "
        r"expected 112 bytes, found 12 bytes",
    ):
        open_frames(path, mesh=FACES)
    path.write_bytes(struct.pack(">ii", 2**31 - 1, 2**31 - 1))
    with pytest.raises(InputFileError, match=r"truncated"):
        open_frames(path, mesh=FACES)
    path.write_bytes(struct.pack(">ii", 0, 4))
    with pytest.raises(InvalidAnimationError, match=r"holds no frames"):
        open_frames(path, mesh=FACES)


def test_point_count_must_match_faces_and_base_mesh(tmp_path: Path) -> None:
    path = tmp_path / "a.mdd"
    path.write_bytes(mdd_bytes(np.zeros((1, 3, 3), np.float32), [0.0]))
    with pytest.raises(InvalidAnimationError, match=r"out of range"):
        open_frames(path, mesh=FACES)  # index 3 does not exist among 3 points
    base = tmp_path / "base.obj"
    base.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\n")
    with pytest.raises(InvalidAnimationError, match=r"a\.mdd.*base\.obj.*found 3"):
        open_frames(path, mesh=base)


def test_frames_stream_lazily(tmp_path: Path) -> None:
    frames = np.zeros((50, 4, 3), np.float32)
    path = tmp_path / "a.mdd"
    path.write_bytes(mdd_bytes(frames, np.arange(50) / 30))
    iterator = iter(open_frames(path, mesh=FACES))
    next(iterator)
    with open(path, "r+b") as stream:
        stream.seek(8 + 4 * 50 + 40 * 48)
        stream.write(struct.pack(">f", 9.0))
    rest = [f[0, 0] for f in iterator]  # frames 1 .. 49
    assert rest[39] == 9.0 and rest[38] == 0.0
