"""Bad input to rtenc: each is a clear one-line error (exit 1) or a documented, tested behaviour."""

import io
import re
from pathlib import Path

import numpy as np
import pytest

import rtcodec
from rtcodec.cli import rtenc

TRIANGLE = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=np.float64)
FRAMES = np.stack([TRIANGLE + [0.1 * i, 0, 0] for i in range(4)])


def _npz(path: Path, vertices, faces) -> Path:
    np.savez(path, vertices=np.asarray(vertices, np.float32), faces=np.asarray(faces, np.int32).reshape(-1, 3))
    return path


def _with(change):
    frames = FRAMES.copy()
    change(frames)
    return frames


def _encode(tmp_path, source, *extra) -> tuple[int, Path]:
    out = tmp_path / "out.rtb"
    code = rtenc.main([str(source), "-o", str(out), "--tol", "0.01", "-q", *extra])
    return code, out


ERRORS = [
    (
        "nan",
        lambda t: _npz(t / "a.npz", _with(lambda f: f.__setitem__((2, 1, 0), np.nan)), [[0, 1, 2]]),
        r"frame 2 vertex 1 coordinate x is not finite",
    ),
    (
        "inf",
        lambda t: _npz(t / "a.npz", _with(lambda f: f.__setitem__((1, 0, 2), np.inf)), [[0, 1, 2]]),
        r"frame 1 vertex 0 coordinate z is not finite",
    ),
    (
        "face out of range",
        lambda t: _npz(t / "a.npz", FRAMES, [[0, 1, 3]]),
        r"face 0 corner 2 is out of range: expected an index in \[0, 3\), found 3",
    ),
    ("zero frames", lambda t: _npz(t / "a.npz", np.zeros((0, 3, 3)), [[0, 1, 2]]), r"animation has no frames"),
    (
        "coordinates near 1e30",
        lambda t: _npz(t / "a.npz", FRAMES + 1e30, [[0, 1, 2]]),
        r"tol is below float32 precision",
    ),
    ("missing file", lambda t: t / "nothing.npz", r"nothing\.npz"),
]


@pytest.mark.parametrize("name, make, message", ERRORS, ids=[e[0] for e in ERRORS])
def test_bad_input_is_one_clear_line(tmp_path, capsys, name, make, message):
    code, out = _encode(tmp_path, make(tmp_path))
    err = capsys.readouterr().err
    assert code == 1
    assert len(err.strip().splitlines()) == 1 and err.startswith("rtenc: error: ")
    assert re.search(message, err), err
    assert not out.exists()


def _obj_dir(path: Path, frames: dict[str, str]) -> Path:
    path.mkdir()
    for name, text in frames.items():
        (path / name).write_text(text)
    return path


QUAD = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 4 3\n"


def test_obj_directory_with_a_missing_frame(tmp_path, capsys):
    folder = _obj_dir(tmp_path / "seq", {"f1.obj": QUAD, "f2.obj": QUAD, "f4.obj": QUAD})
    code, out = _encode(tmp_path, folder)
    assert code == 1 and "missing a frame between 'f2.obj' and 'f4.obj'" in capsys.readouterr().err
    assert not out.exists()


def test_obj_frames_with_different_vertex_counts(tmp_path, capsys):
    folder = _obj_dir(
        tmp_path / "seq", {"a1.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "a2.obj": "v 0 0 0\nv 1 0 0\nf 1 2 2\n"}
    )
    code, _ = _encode(tmp_path, folder)
    err = capsys.readouterr().err
    assert code == 1 and "different vertex count" in err and "a2.obj" in err


def test_polygons_are_fan_triangulated(tmp_path):
    """Documented: OBJ polygons become triangle fans (c0, ci, ci+1), noted in the metadata."""
    folder = _obj_dir(tmp_path / "seq", {"f1.obj": QUAD, "f2.obj": QUAD})
    code, out = _encode(tmp_path, folder)
    assert code == 0
    decoded = rtcodec.decode(out.read_bytes(), smooth=False)
    np.testing.assert_array_equal(decoded.faces, [[0, 1, 3], [0, 3, 2]])
    assert any("fan-triangulated" in note for note in decoded.metadata.get("notes", []))


def test_degenerate_and_duplicate_faces_round_trip(tmp_path):
    """Documented: faces are the user's; degenerate and duplicate ones are kept exactly."""
    faces = [[0, 1, 2], [0, 0, 1], [0, 1, 2], [2, 1, 0]]
    code, out = _encode(tmp_path, _npz(tmp_path / "a.npz", FRAMES, faces))
    assert code == 0
    np.testing.assert_array_equal(rtcodec.decode(out.read_bytes()).faces, faces)


@pytest.mark.parametrize(
    "frames", [FRAMES[:1], np.zeros((4, 1, 3)) + np.arange(4)[:, None, None]], ids=["one frame", "one vertex"]
)
def test_tiny_animations_encode_within_tol(tmp_path, frames):
    faces = [[0, 1, 2]] if frames.shape[1] == 3 else np.zeros((0, 3))
    code, out = _encode(tmp_path, _npz(tmp_path / "a.npz", frames, faces))
    assert code == 0
    decoded = rtcodec.decode(out.read_bytes(), smooth=False).vertices
    assert np.abs(decoded - frames.astype(np.float32)).max() <= 0.01


def test_huge_coordinates_are_fine_lossless(tmp_path):
    out = tmp_path / "out.rtb"
    code = rtenc.main([str(_npz(tmp_path / "a.npz", FRAMES * 1e30, [[0, 1, 2]])), "-o", str(out), "--tol", "0", "-q"])
    assert code == 0
    np.testing.assert_array_equal(rtcodec.decode(out.read_bytes()).vertices, (FRAMES * 1e30).astype(np.float32))


@pytest.mark.parametrize("source", [Path("walk.rtb"), "walk.rtb", io.BytesIO(b"")], ids=["Path", "str", "file"])
def test_decode_given_a_path_or_a_file_points_to_open(source):
    with pytest.raises(
        rtcodec.InvalidArgumentError, match=r"use rtcodec\.open\(\).*found (PosixPath|WindowsPath|str|BytesIO)"
    ):
        rtcodec.decode(source)


def test_decode_takes_any_bytes_like_stream():
    data = rtcodec.encode(
        rtcodec.Animation(np.zeros((1, 3, 3), np.float32) + np.eye(3, dtype=np.float32), np.array([[0, 1, 2]])),
        tol=0.01,
    )
    for stream in (data, bytearray(data), memoryview(data)):
        assert rtcodec.decode(stream).vertices.shape == (1, 3, 3)
    with pytest.raises(rtcodec.InvalidArgumentError, match="found list"):
        rtcodec.Decoder().feed(list(data))
