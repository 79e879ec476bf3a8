"""npz animations: shared data, round trip, fps key, bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import shared_path

from rtcodec.errors import InputFileError, InvalidAnimationError
from rtcodec.io import open_frames, read_animation, write_animation
from rtcodec.model import Animation


def test_reads_the_shared_chicken() -> None:
    animation = read_animation(shared_path("anim", "chicken-crossing", "chickenCrossing.npz"))
    assert animation.vertices.shape == (400, 3030, 3)
    assert animation.faces.shape == (5664, 3)
    assert animation.fps == 30.0  # no fps key: the default
    source = open_frames(shared_path("anim", "chicken-crossing", "chickenCrossing.npz"))
    assert source.frame_count == 400 and source.vertex_count == 3030


def test_round_trip_is_bit_exact_with_fps(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    vertices = rng.standard_normal((4, 10, 3)).astype(np.float32)
    faces = rng.integers(0, 10, (7, 3)).astype(np.int32)
    write_animation(tmp_path / "a.npz", Animation(vertices, faces, fps=12.5))
    back = read_animation(tmp_path / "a.npz")
    assert back.vertices.tobytes() == vertices.tobytes()
    assert back.faces.tobytes() == faces.tobytes()
    assert back.fps == 12.5
    assert read_animation(tmp_path / "a.npz", fps=50).fps == 50.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz"]


def test_extra_keys_are_ignored(tmp_path: Path) -> None:
    np.savez(
        tmp_path / "x.npz",
        vertices=np.zeros((1, 3, 3), np.float32),
        faces=np.array([[0, 1, 2]]),
        names=np.array(["a", "b"]),
    )
    assert read_animation(tmp_path / "x.npz").vertex_count == 3


@pytest.mark.parametrize(
    "arrays, error, message",
    [
        ({"vertices": np.zeros((1, 3, 3))}, InputFileError, r"lacks required arrays.*'vertices'"),
        (
            {"vertices": np.full((1, 3, 3), np.nan), "faces": np.array([[0, 1, 2]])},
            InvalidAnimationError,
            r"not finite.*bad\.npz",
        ),
        (
            {"vertices": np.zeros((1, 3, 3)), "faces": np.array([[0, 1, 3]])},
            InvalidAnimationError,
            r"face 0 corner 2 is out of range.*bad\.npz",
        ),
        (
            {"vertices": np.zeros((0, 3, 3)), "faces": np.array([[0, 1, 2]])},
            InvalidAnimationError,
            r"no frames.*bad\.npz",
        ),
        (
            {"vertices": np.zeros((1, 3, 3)), "faces": np.array([[0, 1, 2]]), "fps": np.ones(2)},
            InputFileError,
            r"'fps' must be one number",
        ),
    ],
)
def test_bad_contents(tmp_path: Path, arrays: dict, error: type, message: str) -> None:
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(error, match=message):
        read_animation(tmp_path / "bad.npz")


def test_not_a_zip(tmp_path: Path) -> None:
    (tmp_path / "junk.npz").write_bytes(b"not a zip file at all")
    with pytest.raises(InputFileError, match=r"cannot read npz file.*junk\.npz"):
        read_animation(tmp_path / "junk.npz")
