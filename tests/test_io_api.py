"""Dispatch of open_frames / read_animation / write_animation / list_clips, and atomic writes."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from rtcodec.errors import InputFileError, InvalidAnimationError, UnsupportedInputError
from rtcodec.io import list_clips, open_frames, read_animation, write_animation
from rtcodec.model import Animation, FrameSource

FACES = np.array([[0, 1, 2]])


def test_missing_file_names_the_path(tmp_path: Path) -> None:
    for name in ("gone.npz", "gone.pc2", "gone.glb", "gone.obj"):
        with pytest.raises(InputFileError, match=rf"file not found.*{name}"):
            open_frames(tmp_path / name, mesh=FACES)


def test_unknown_extension_names_the_path(tmp_path: Path) -> None:
    (tmp_path / "clip.fbx").write_bytes(b"x")
    with pytest.raises(UnsupportedInputError, match=r"unknown animation file type.*found '\.fbx'.*clip\.fbx"):
        read_animation(tmp_path / "clip.fbx")
    with pytest.raises(UnsupportedInputError, match=r"no writer for this file type.*\.glb"):
        write_animation(tmp_path / "out.glb", Animation(np.zeros((1, 3, 3)), FACES))
    with pytest.raises(UnsupportedInputError, match=r"unknown animation file type"):
        list_clips(tmp_path / "clip.fbx")
    write_animation(tmp_path / "a.npz", Animation(np.zeros((1, 3, 3)), FACES))
    with pytest.raises(UnsupportedInputError, match=r"only glTF files have clips.*a\.npz"):
        list_clips(tmp_path / "a.npz")


class Failing:
    """A frame source that fails after two frames."""

    faces = FACES
    vertex_count = 3
    frame_count = 5
    fps = 30.0

    def __iter__(self) -> Iterator[np.ndarray]:
        yield np.zeros((3, 3), np.float32)
        yield np.ones((3, 3), np.float32)
        raise InvalidAnimationError("source broke")


@pytest.mark.parametrize("name", ["a.pc2", "a.mdd", "a.npz", "seq"])
def test_failed_writes_leave_nothing_behind(tmp_path: Path, name: str) -> None:
    with pytest.raises(InvalidAnimationError, match="source broke"):
        write_animation(tmp_path / name, Failing())
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", ["a.pc2", "a.mdd", "a.npz", "seq"])
def test_writers_reject_bad_frames(tmp_path: Path, name: str) -> None:
    class NonFinite(Failing):
        def __iter__(self) -> Iterator[np.ndarray]:
            yield np.full((3, 3), np.nan, np.float32)

    with pytest.raises(InvalidAnimationError, match=r"not finite"):
        write_animation(tmp_path / name, NonFinite())
    assert list(tmp_path.iterdir()) == []


def test_every_writer_round_trips_through_every_reader(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    animation = Animation(rng.standard_normal((3, 3, 3)).astype(np.float32), FACES, fps=30)
    for name in ("a.npz", "a.pc2", "a.mdd", "seq"):
        write_animation(tmp_path / name, animation)
        source = open_frames(tmp_path / name, mesh=FACES)
        assert isinstance(source, FrameSource)
        assert source.frame_count == 3 and source.fps == 30.0
        back = read_animation(tmp_path / name, mesh=FACES)
        assert back.vertices.tobytes() == animation.vertices.tobytes(), name
        assert np.array_equal(back.faces, FACES)
        # a streamed source can itself be written (copy pc2 -> obj and back)
        write_animation(tmp_path / f"copy-{name}.pc2", source)
        assert (
            read_animation(tmp_path / f"copy-{name}.pc2", mesh=FACES).vertices.tobytes() == animation.vertices.tobytes()
        )


def test_preview_tool_renders_a_png(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    import importlib.util

    script = Path(__file__).resolve().parent.parent / "tools" / "preview_bake.py"
    spec = importlib.util.spec_from_file_location("preview_bake", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    vertices = np.zeros((5, 3, 3), np.float32)
    vertices[:, 1, 0] = 1
    vertices[:, 2, 1] = np.arange(1, 6)
    write_animation(tmp_path / "a.npz", Animation(vertices, FACES))
    assert module.choose_frames(5, 6) == [0, 1, 2, 3, 4]
    assert module.choose_frames(100, 3) == [0, 50, 99]
    assert module.main([str(tmp_path / "a.npz"), "--frames", "3", "-o", str(tmp_path / "p.png")]) == 0
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert module.main([str(tmp_path / "missing.npz"), "-o", str(tmp_path / "q.png")]) == 1
