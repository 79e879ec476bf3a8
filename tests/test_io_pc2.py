"""PC2 point caches: layout, round trip, lazy streaming, size checks, base meshes."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from rtcodec.errors import InputFileError, InvalidAnimationError, InvalidArgumentError
from rtcodec.io import open_frames, read_animation, write_animation
from rtcodec.model import Animation

BASE_OBJ = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n"


def pc2_bytes(frames: np.ndarray, *, start: float = 1.0, rate: float = 1.0) -> bytes:
    header = struct.pack("<12siiffi", b"POINTCACHE2\0", 1, frames.shape[1], start, rate, frames.shape[0])
    return header + frames.astype("<f4").tobytes()


@pytest.fixture
def base_mesh(tmp_path: Path) -> Path:
    path = tmp_path / "base.obj"
    path.write_text(BASE_OBJ)
    return path


def test_reads_a_blender_style_file(tmp_path: Path, base_mesh: Path) -> None:
    frames = np.arange(2 * 4 * 3, dtype=np.float32).reshape(2, 4, 3)
    (tmp_path / "a.pc2").write_bytes(pc2_bytes(frames, start=1.0, rate=1.0))
    animation = read_animation(tmp_path / "a.pc2", mesh=base_mesh)
    assert animation.vertices.tobytes() == frames.tobytes()
    assert animation.faces.tolist() == [[0, 1, 2], [1, 3, 2]]
    assert animation.fps == 30.0
    assert animation.metadata["pc2_start_frame"] == 1.0
    assert read_animation(tmp_path / "a.pc2", mesh=base_mesh, fps=12).fps == 12.0
    (tmp_path / "b.pc2").write_bytes(pc2_bytes(frames, rate=2.0))  # one sample every 2 frames
    assert read_animation(tmp_path / "b.pc2", mesh=base_mesh).fps == 15.0


@pytest.mark.parametrize("fps", [24.0, 30.0, 29.97, 60.0])
def test_round_trip_is_bit_exact(tmp_path: Path, fps: float) -> None:
    rng = np.random.default_rng(2)
    vertices = (rng.standard_normal((5, 40, 3)) * 1e3).astype(np.float32)
    faces = rng.integers(0, 40, (30, 3))
    write_animation(tmp_path / "a.pc2", Animation(vertices, faces, fps=fps))
    back = read_animation(tmp_path / "a.pc2", mesh=faces)
    assert back.vertices.tobytes() == vertices.tobytes()
    assert back.fps == pytest.approx(fps, rel=1e-6)
    assert (tmp_path / "a.pc2").stat().st_size == 32 + 5 * 40 * 12


def test_header_and_body_truncation_name_sizes_and_path(tmp_path: Path, base_mesh: Path) -> None:
    data = pc2_bytes(np.zeros((3, 4, 3), np.float32))
    path = tmp_path / "cut.pc2"
    path.write_bytes(data[:20])
    with pytest.raises(
        InputFileError,
        match=r"PC2 header is truncated: expected 32 bytes, "
        r"found 20 bytes.*cut\.pc2",
    ):
        read_animation(path, mesh=base_mesh)
    path.write_bytes(data[:-1])
    with pytest.raises(
        InputFileError,
        match=r"PC2 file is truncated \(3 samples of 4 points\): "
        r"expected 176 bytes, found 175 bytes.*cut\.pc2",
    ):
        open_frames(path, mesh=base_mesh)
    path.write_bytes(data + b"\0")
    with pytest.raises(InputFileError, match=r"trailing bytes"):
        open_frames(path, mesh=base_mesh)


def test_huge_declared_counts_are_refused_before_reading(tmp_path: Path, base_mesh: Path) -> None:
    path = tmp_path / "liar.pc2"
    path.write_bytes(struct.pack("<12siiffi", b"POINTCACHE2\0", 1, 4, 0.0, 1.0, 2**31 - 1))
    with pytest.raises(InputFileError, match=r"expected 103079215088 bytes, found 32 bytes"):
        open_frames(path, mesh=base_mesh)


@pytest.mark.parametrize(
    "header, message",
    [
        ((b"POINTCACHE3\0", 1, 4, 0.0, 1.0, 0), r"not a PC2 file"),
        ((b"POINTCACHE2\0", 2, 4, 0.0, 1.0, 0), r"unsupported PC2 version"),
        ((b"POINTCACHE2\0", 1, 0, 0.0, 1.0, 0), r"point count must be positive"),
        ((b"POINTCACHE2\0", 1, 4, 0.0, 0.0, 0), r"sample rate must be positive"),
        ((b"POINTCACHE2\0", 1, 4, 0.0, 1.0, 0), r"holds no samples"),
    ],
)
def test_bad_headers(tmp_path: Path, base_mesh: Path, header: tuple, message: str) -> None:
    path = tmp_path / "bad.pc2"
    path.write_bytes(struct.pack("<12siiffi", *header))
    with pytest.raises((InputFileError, InvalidAnimationError), match=message):
        open_frames(path, mesh=base_mesh)


def test_point_count_must_match_base_mesh(tmp_path: Path, base_mesh: Path) -> None:
    (tmp_path / "a.pc2").write_bytes(pc2_bytes(np.zeros((2, 5, 3), np.float32)))
    with pytest.raises(
        InvalidAnimationError,
        match=r"a\.pc2.*base\.obj.*expected 4 \(base mesh vertices\), "
        r"found 5 \(cache points\)",
    ):
        open_frames(tmp_path / "a.pc2", mesh=base_mesh)
    with pytest.raises(InvalidArgumentError, match=r"give a base mesh \(mesh=, rtenc --mesh"):
        open_frames(tmp_path / "a.pc2")


def test_non_finite_sample_names_frame_and_offset(tmp_path: Path, base_mesh: Path) -> None:
    frames = np.zeros((3, 4, 3), np.float32)
    frames[2, 1, 2] = np.inf
    (tmp_path / "a.pc2").write_bytes(pc2_bytes(frames))
    source = open_frames(tmp_path / "a.pc2", mesh=base_mesh)
    with pytest.raises(InvalidAnimationError, match=r"frame 2 vertex 1 coordinate z is not finite.*byte offset 148"):
        list(source)


def test_frames_are_read_lazily_one_at_a_time(tmp_path: Path, base_mesh: Path) -> None:
    frames = np.zeros((200, 4, 3), np.float32)
    frames[:, 0, 0] = np.arange(200)
    path = tmp_path / "long.pc2"
    path.write_bytes(pc2_bytes(frames))
    source = open_frames(path, mesh=base_mesh)
    assert source.frame_count == 200
    iterator = iter(source)
    assert next(iterator)[0, 0] == 0.0
    with open(path, "r+b") as stream:  # change sample 150 on disk after the first read
        stream.seek(32 + 150 * 48)
        stream.write(struct.pack("<f", -1.0))
    seen = [frame[0, 0] for frame in iterator]
    assert len(seen) == 199
    assert seen[149] == -1.0 and seen[148] == 149.0


@pytest.mark.parametrize("suffix", [".ply", ".off"])
def test_base_mesh_formats_keep_vertex_order(tmp_path: Path, suffix: str) -> None:
    vertices = [[5, 0, 0], [0, 0, 0], [0, 5, 0], [5, 5, 0], [5, 0, 0]]  # a duplicate on purpose
    faces = [[4, 2, 1], [0, 3, 2]]
    path = tmp_path / f"base{suffix}"
    if suffix == ".ply":
        lines = [
            "ply",
            "format ascii 1.0",
            "element vertex 5",
            "property float x",
            "property float y",
            "property float z",
            "element face 2",
            "property list uchar int vertex_indices",
            "end_header",
        ]
    else:
        lines = ["OFF", "5 2 0"]
    lines += [" ".join(map(str, v)) for v in vertices] + ["3 " + " ".join(map(str, f)) for f in faces]
    path.write_text("\n".join(lines) + "\n")
    (tmp_path / "a.pc2").write_bytes(pc2_bytes(np.ones((1, 5, 3), np.float32)))
    animation = read_animation(tmp_path / "a.pc2", mesh=path)
    assert animation.faces.tolist() == faces


def test_stl_base_mesh_has_three_corners_per_face(tmp_path: Path) -> None:
    import trimesh

    trimesh.Trimesh(
        vertices=[[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], faces=[[0, 1, 2], [1, 3, 2]], process=False
    ).export(tmp_path / "base.stl")
    (tmp_path / "a.pc2").write_bytes(pc2_bytes(np.ones((1, 6, 3), np.float32)))
    animation = read_animation(tmp_path / "a.pc2", mesh=tmp_path / "base.stl")
    assert animation.faces.tolist() == [[0, 1, 2], [3, 4, 5]]
    (tmp_path / "bad.ply").write_text("ply\nformat ascii 1.0\nelement vertex 9\n")
    with pytest.raises(InputFileError, match=r"bad\.ply"):
        read_animation(tmp_path / "a.pc2", mesh=tmp_path / "bad.ply")
