"""OBJ sequences: vectorised parsing, sequence checks, writer round trip."""

from __future__ import annotations

from pathlib import Path

import hypothesis.strategies as st
import numpy as np
import pytest
from conftest import shared_path
from hypothesis import given
from hypothesis.extra.numpy import arrays

from rtcodec.errors import InputFileError, InvalidAnimationError
from rtcodec.io import open_frames, read_animation, write_animation
from rtcodec.io.obj import face_lines_text, format_obj, natural_sort_key, parse_obj
from rtcodec.model import Animation


def awkward_floats(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """float32 values spanning many exponents, with signed zeros and subnormals."""
    values = (rng.standard_normal(shape) * 10.0 ** rng.integers(-30, 30, shape)).astype(np.float32)
    flat = values.reshape(-1)
    flat[:4] = [0.0, -0.0, np.float32(1e-45), np.finfo(np.float32).max]
    return values


def test_write_read_round_trip_is_bit_exact(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    vertices = awkward_floats(rng, (3, 50, 3))
    faces = rng.integers(0, 50, (40, 3)).astype(np.int32)
    animation = Animation(vertices, faces, fps=24)
    write_animation(tmp_path / "seq", animation)
    names = sorted(p.name for p in (tmp_path / "seq").iterdir())
    assert names == ["frame_0001.obj", "frame_0002.obj", "frame_0003.obj"]
    back = read_animation(tmp_path / "seq")
    assert back.vertices.tobytes() == animation.vertices.tobytes()
    assert np.array_equal(back.faces, faces)
    assert [p.name for p in tmp_path.iterdir()] == ["seq"]  # no temporary left behind


def test_pcow_obj_frames_equal_the_npz() -> None:
    folder = shared_path("anim", "pcow-obj-first8")
    reference = read_animation(shared_path("anim", "pcow", "pcow.npz"))
    animation = read_animation(folder)
    assert animation.vertices.shape == (8, 2904, 3)
    assert np.array_equal(animation.faces, reference.faces)
    np.testing.assert_allclose(animation.vertices, reference.vertices[:8], atol=1e-6, rtol=0)
    glob_read = read_animation(str(folder / "[1-3].obj"))
    assert np.array_equal(glob_read.vertices, animation.vertices[:3])


def test_natural_sort_order(tmp_path: Path) -> None:
    for index in (10, 2, 1):
        (tmp_path / f"frame{index}.obj").write_text(f"v {index} 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\n")
    (tmp_path / "notes.txt").write_text("ignored")
    source = open_frames(str(tmp_path / "frame*.obj"))  # a glob selects frames: 1, 2, 10 on purpose
    assert source.frame_count == 3
    assert [frame[0, 0] for frame in source] == [1.0, 2.0, 10.0]
    assert sorted(["f10", "f2", "f1"], key=natural_sort_key) == ["f1", "f2", "f10"]


def test_faces_forms_negative_indices_and_polygons() -> None:
    data = (
        b"# comment\nmtllib x.mtl\no thing\nv 0 0 0\nv 1 0 0 1.0\nv 1 1 0 0.5 0.5 0.5\n"
        b"v 0 1 0\nvt 0 0\nvn 0 0 1\nusemtl m\ns 1\n"
        b"f 1/1/1 2/1/1 3/1/1\r\nf -4//1 -2//1 -1//1\nf 1/1 2/1 3/1 4/1\n"
        b"v 0 0 1\nf 1 2 3 4 -1\nl 1 2\n"
    )
    mesh = parse_obj(data)
    assert mesh.vertices.tolist() == [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1]]
    assert mesh.faces.tolist() == [[0, 1, 2], [0, 2, 3], [0, 1, 2], [0, 2, 3], [0, 1, 2], [0, 2, 3], [0, 3, 4]]
    assert mesh.polygon_count == 2
    assert any("fan-triangulated" in note for note in mesh.notes)
    assert any("'l' and 'p'" in note for note in mesh.notes)


def test_polygon_note_reaches_metadata(tmp_path: Path) -> None:
    (tmp_path / "1.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n")
    animation = read_animation(tmp_path)
    assert len(animation.faces) == 2
    assert "1 polygons with more than 3 corners were fan-triangulated" in animation.metadata["notes"]


def write_frames(folder: Path, frames: list[str]) -> None:
    folder.mkdir()
    for index, text in enumerate(frames):
        (folder / f"f_{index + 1}.obj").write_text(text)


def test_different_vertex_count_names_the_first_differing_file(tmp_path: Path) -> None:
    good = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
    write_frames(tmp_path / "s", [good, good, good + "v 2 2 2\n", good + "v 3 3 3\n"])
    with pytest.raises(InvalidAnimationError, match=r"different vertex count.*expected 3, found 4.*f_3\.obj"):
        read_animation(tmp_path / "s")


def test_different_faces_names_the_file(tmp_path: Path) -> None:
    head = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\n"
    same_but_spaced = head + "f  1 2 3\nf 2 4 3\n"
    write_frames(tmp_path / "s", [head + "f 1 2 3\nf 2 4 3\n", same_but_spaced, head + "f 1 2 3\nf 2 3 4\n"])
    with pytest.raises(InvalidAnimationError, match=r"different faces.*f_3\.obj"):
        read_animation(tmp_path / "s")


@pytest.mark.parametrize(
    "text, error, message",
    [
        (
            "v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
            InvalidAnimationError,
            r"vertex 0 coordinate z is not finite.*bad\.obj",
        ),
        (
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n",
            InvalidAnimationError,
            r"'f' line 1: vertex index out of range: expected an index in \[1, 3\], found 4",
        ),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -4\n", InvalidAnimationError, r"out of range"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", InputFileError, r"index 0"),
        ("v 0 0\nv 1 0 0\nv 0 1 0\n", InputFileError, r"'v' line 1 has too few coordinates"),
        ("v 0 0 x\nv 1 0 0\nv 0 1 0\n", InputFileError, r"not a number.*bad\.obj"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", InputFileError, r"'f' line 1 has too few corners"),
        ("# nothing\n", InvalidAnimationError, r"no vertices.*bad\.obj"),
    ],
)
def test_bad_obj_content(tmp_path: Path, text: str, error: type, message: str) -> None:
    (tmp_path / "bad.obj").write_text(text)
    with pytest.raises(error, match=message):
        read_animation(tmp_path / "bad.obj")


def test_empty_directory_and_unmatched_glob(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputFileError, match=r"no OBJ frame files found in directory"):
        read_animation(tmp_path / "empty")
    with pytest.raises(InputFileError, match=r"no OBJ frame files found in pattern"):
        read_animation(str(tmp_path / "nothing*.obj"))


def test_streaming_reads_files_one_at_a_time(tmp_path: Path) -> None:
    good = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
    write_frames(tmp_path / "s", [good, good, good])
    source = open_frames(tmp_path / "s")
    frames = iter(source)
    next(frames)
    (tmp_path / "s" / "f_3.obj").write_text(good.replace("v 1 0 0", "v 7 0 0"))
    rest = list(frames)
    assert rest[1][1, 0] == 7.0  # read after the change: files are read lazily


def test_writer_refuses_non_empty_directory(tmp_path: Path) -> None:
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "keep.txt").write_text("x")
    animation = Animation(np.zeros((1, 3, 3), np.float32), [[0, 1, 2]])
    with pytest.raises(InputFileError, match=r"output directory is not empty"):
        write_animation(tmp_path / "out", animation)
    write_animation(tmp_path / "fresh", animation)
    assert (tmp_path / "fresh" / "frame_0001.obj").read_text().endswith("f 1 2 3\n")


@given(
    arrays(
        np.float32,
        st.tuples(st.integers(1, 30), st.just(3)),
        elements=st.floats(width=32, allow_nan=False, allow_infinity=False),
    )
)
def test_formatted_floats_parse_back_bit_exact(vertices: np.ndarray) -> None:
    face_text = face_lines_text(np.zeros((1, 3), np.int64))
    mesh = parse_obj(format_obj(vertices, face_text, comment="x"))
    assert mesh.vertices.tobytes() == vertices.tobytes()
    assert mesh.faces.tolist() == [[0, 0, 0]]


def test_line_continuation_joins_lines(tmp_path: Path) -> None:
    (tmp_path / "cont.obj").write_text("v 0 0 0\nv 1 0 \\\n 0\nv 0 1 0\nf 1 2 \\\n 3\n")
    animation = read_animation(tmp_path / "cont.obj")
    np.testing.assert_array_equal(animation.vertices[0], [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_array_equal(animation.faces, [[0, 1, 2]])


def test_directory_with_a_missing_frame_is_an_error(tmp_path: Path) -> None:
    for index in (1, 2, 4):
        (tmp_path / f"walk_{index:04d}.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(InputFileError, match=r"missing a frame between 'walk_0002.obj' and 'walk_0004.obj'"):
        open_frames(tmp_path)


def test_directory_with_a_constant_step_is_fine(tmp_path: Path) -> None:
    for index in (0, 2, 4, 6):
        (tmp_path / f"f{index}.obj").write_text(f"v {index} 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    assert [frame[0, 0] for frame in open_frames(tmp_path)] == [0.0, 2.0, 4.0, 6.0]
