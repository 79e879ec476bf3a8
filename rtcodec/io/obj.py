"""Wavefront OBJ: a vectorised reader for meshes and per-frame sequences, and a writer.

Reading keeps the vertex order of the ``v`` lines exactly (no welding, no reordering) and
ignores ``vt``/``vn``/``o``/``g``/``s``/``usemtl``/``mtllib`` lines. Only the first three
numbers of a ``v`` line are used (a ``w`` or vertex colours are dropped).

``f`` lines may use the ``v``, ``v/vt``, ``v//vn`` and ``v/vt/vn`` forms; only the position
index is kept. Indices are 1-based; negative indices count back from the last ``v`` line
before the face. A face with k > 3 corners is fan-triangulated as ``(c0, c[i], c[i+1])``
for ``i = 1 .. k-2``; the count of such polygons is returned (callers record it in
metadata, no warning is emitted). ``l`` and ``p`` elements are ignored. A trailing backslash continues
a line on the next one.

A sequence is one OBJ per frame: faces are parsed from the first file; every later file must
have the same vertex count and the same ``f`` lines (compared byte for byte, and as parsed
arrays when the bytes differ).

Writing uses ``%.9g`` so that every float32 coordinate reads back bit for bit.
"""

from __future__ import annotations

import glob as globlib
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputFileError, InvalidAnimationError, describe
from ._files import atomic_directory, require_file

__all__ = [
    "ObjMesh",
    "ObjSequenceHeader",
    "face_lines_text",
    "parse_obj",
    "read_obj",
    "find_obj_sequence",
    "natural_sort_key",
    "read_obj_sequence_first",
    "iter_obj_sequence",
    "format_obj",
    "write_obj_sequence",
    "frame_file_name",
    "FRAME_FILE_PATTERN",
]

FRAME_FILE_PATTERN = re.compile(r"frame_[0-9]+\.obj")
"""Names of the files :func:`write_obj_sequence` writes."""

_VERTEX_LINE = re.compile(rb"^v[ \t]+([^\n]*)", re.MULTILINE)
_FACE_LINE = re.compile(rb"^f[ \t]+([^\n]*)", re.MULTILINE)
_VERTEX_OR_FACE_LINE = re.compile(rb"^([vf])[ \t]", re.MULTILINE)
_SLASH_PART = re.compile(rb"/\S*")
_OTHER_ELEMENT = re.compile(rb"^[lp][ \t]", re.MULTILINE)
_CONTINUATION = re.compile(rb"\\\r?\n")
_WHITESPACE = np.zeros(256, dtype=bool)
_WHITESPACE[[9, 10, 11, 12, 13, 32]] = True


@dataclass
class ObjMesh:
    """Plain arrays parsed from one OBJ file."""

    vertices: np.ndarray  # float32 (n, 3)
    faces: np.ndarray  # int32 (f, 3), 0-based
    polygon_count: int = 0  # faces with more than 3 corners, fan-triangulated
    notes: list[str] = field(default_factory=list)


def natural_sort_key(text: str) -> list[object]:
    """Sort key that orders digit runs by value: ``frame2`` before ``frame10``."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", text)]


def _tokens_per_line(text: bytes, line_count: int) -> np.ndarray:
    """Number of whitespace-separated tokens on each ``\\n``-separated line of ``text``."""
    if line_count == 0:
        return np.zeros(0, dtype=np.int64)
    codes = np.frombuffer(text, dtype=np.uint8)
    space = _WHITESPACE[codes]
    token_start = ~space
    token_start[1:] &= space[:-1]
    line_of_byte = np.cumsum(codes == 10)
    return np.bincount(line_of_byte[token_start], minlength=line_count)[:line_count]


def _strip_comments(lines: list[bytes]) -> list[bytes]:
    return [line.split(b"#", 1)[0] for line in lines]


def _parse_vertex_lines(lines: list[bytes], path: object) -> np.ndarray:
    if not lines:
        return np.zeros((0, 3), dtype=np.float32)
    text = b"\n".join(lines)
    if b"#" in text:
        text = b"\n".join(_strip_comments(lines))
    counts = _tokens_per_line(text, len(lines))
    try:
        values = np.array(text.split(), dtype=np.float64)
    except ValueError as error:
        raise InputFileError(
            describe("a 'v' line holds a token that is not a number", found=str(error), path=path)
        ) from error
    if counts.min() < 3:
        line = int(np.argmin(counts))
        raise InputFileError(
            describe(f"'v' line {line + 1} has too few coordinates", expected="3", found=int(counts[line]), path=path)
        )
    if np.all(counts == 3):
        coords = values.reshape(-1, 3)
    else:
        starts = np.cumsum(counts) - counts
        coords = values[starts[:, None] + np.arange(3)]
    vertices = coords.astype(np.float32)
    finite = np.isfinite(vertices)
    if not finite.all():
        vertex, axis = divmod(int(np.flatnonzero(~finite)[0]), 3)
        raise InvalidAnimationError(
            describe(
                f"vertex {vertex} coordinate {'xyz'[axis]} is not finite",
                expected="a finite float32",
                found=float(coords[vertex, axis]),
                path=path,
            )
        )
    return vertices


def _join_continuations(data: bytes) -> bytes:
    """A trailing backslash continues a line on the next one (OBJ's line continuation)."""
    return _CONTINUATION.sub(b" ", data) if b"\\" in data else data


def _vertex_count_before_faces(data: bytes) -> np.ndarray:
    """For each ``f`` line, in order, the number of ``v`` lines before it (for negative indices)."""
    kinds = np.frombuffer(b"".join(m.group(1) for m in _VERTEX_OR_FACE_LINE.finditer(data)), dtype=np.uint8)
    is_vertex = kinds == ord("v")
    return np.cumsum(is_vertex)[~is_vertex]


def _parse_face_lines(data: bytes, lines: list[bytes], vertex_count: int, path: object) -> tuple[np.ndarray, int]:
    """Return (int32 (f, 3) 0-based triangles, polygons fan-triangulated)."""
    if not lines:
        return np.zeros((0, 3), dtype=np.int32), 0
    text = b"\n".join(lines)
    if b"#" in text:
        text = b"\n".join(_strip_comments(lines))
    text = _SLASH_PART.sub(b"", text)
    counts = _tokens_per_line(text, len(lines))
    try:
        flat = np.array(text.split(), dtype=np.int64)
    except (ValueError, OverflowError) as error:
        raise InputFileError(
            describe("an 'f' line holds a token that is not an integer index", found=str(error), path=path)
        ) from error
    if counts.min() < 3:
        line = int(np.argmin(counts))
        raise InputFileError(
            describe(
                f"'f' line {line + 1} has too few corners", expected="at least 3", found=int(counts[line]), path=path
            )
        )
    if (flat == 0).any():
        raise InputFileError(describe("an 'f' line holds index 0", expected="1-based indices", path=path))
    negative = flat < 0
    if negative.any():
        defined = np.repeat(_vertex_count_before_faces(data), counts)
        flat = np.where(negative, defined + flat, flat - 1)
    else:
        flat = flat - 1
    bad = (flat < 0) | (flat >= vertex_count)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        line = int(np.searchsorted(np.cumsum(counts), first, side="right"))
        raise InvalidAnimationError(
            describe(
                f"'f' line {line + 1}: vertex index out of range",
                expected=f"an index in [1, {vertex_count}]",
                found=int(flat[first]) + 1,
                path=path,
            )
        )
    starts = np.cumsum(counts) - counts
    if np.all(counts == 3):
        faces = flat.reshape(-1, 3)
        polygon_count = 0
    else:
        triangles_per_line = counts - 2
        line_of_triangle = np.repeat(np.arange(len(counts)), triangles_per_line)
        first_triangle = np.cumsum(triangles_per_line) - triangles_per_line
        corner = np.arange(line_of_triangle.size) - first_triangle[line_of_triangle]
        base = starts[line_of_triangle]
        faces = np.stack([flat[base], flat[base + corner + 1], flat[base + corner + 2]], axis=1)
        polygon_count = int(np.count_nonzero(counts > 3))
    return np.ascontiguousarray(faces, dtype=np.int32), polygon_count


def parse_obj(data: bytes, *, path: object = None) -> ObjMesh:
    """Parse OBJ bytes into vertices (file order) and triangles (fan-triangulated)."""
    data = _join_continuations(data)
    vertices = _parse_vertex_lines(_VERTEX_LINE.findall(data), path)
    faces, polygon_count = _parse_face_lines(data, _FACE_LINE.findall(data), len(vertices), path)
    notes = []
    if polygon_count:
        notes.append(f"{polygon_count} polygons with more than 3 corners were fan-triangulated")
    if _OTHER_ELEMENT.search(data):
        notes.append("'l' and 'p' elements were ignored")
    return ObjMesh(vertices, faces, polygon_count, notes)


def _read_bytes(path: Path) -> bytes:
    require_file(path)
    try:
        return path.read_bytes()
    except OSError as error:
        raise InputFileError(describe(f"cannot read file ({error.strerror})", path=path)) from error


def read_obj(path: str | Path) -> ObjMesh:
    """Read one OBJ file."""
    path = Path(path)
    return parse_obj(_read_bytes(path), path=path)


def find_obj_sequence(path_or_pattern: str | Path) -> list[Path]:
    """The frame files of a sequence: every ``*.obj`` in a directory, or a glob's matches.

    Sorted in natural order (digit runs by value). Raises :class:`InputFileError` when none match.
    """
    text = str(path_or_pattern)
    if Path(text).is_dir():
        files = [p for p in Path(text).iterdir() if p.suffix.lower() == ".obj" and p.is_file()]
        where = f"directory {text!r}"
    else:
        files = [Path(p) for p in globlib.glob(text) if Path(p).is_file()]
        where = f"pattern {text!r}"
    if not files:
        raise InputFileError(describe(f"no OBJ frame files found in {where}", expected="at least one file"))
    files = sorted(files, key=lambda p: natural_sort_key(str(p)))
    if Path(text).is_dir():
        _check_no_missing_frame(files)
    return files


_TRAILING_NUMBER = re.compile(r"(\d+)\D*$")


def _check_no_missing_frame(files: list[Path]) -> None:
    """In a directory whose file names all end in a frame number, the numbers must advance by one
    constant step (1, 2, 3 or 0, 2, 4); a skipped number is a missing frame, reported by name.
    (A glob selects frames explicitly and is not checked.)"""
    matches = [_TRAILING_NUMBER.search(p.stem) for p in files]
    if len(files) < 3 or not all(matches):
        return
    numbers = np.array([int(m.group(1)) for m in matches], dtype=np.int64)
    steps = np.diff(numbers)
    step = int(np.min(steps)) if steps.size else 1
    if step <= 0:
        return  # repeated numbers: not a numbered sequence
    gap = np.flatnonzero(steps != step)
    if gap.size:
        before, after = files[gap[0]], files[gap[0] + 1]
        raise InputFileError(
            describe(
                f"OBJ sequence is missing a frame between {before.name!r} and {after.name!r}",
                expected=f"frame numbers advancing by {step}",
                found=f"{numbers[gap[0]]} then {numbers[gap[0] + 1]}",
                path=after.parent,
            )
        )


@dataclass
class ObjSequenceHeader:
    """What the first frame fixes for the whole sequence."""

    files: list[Path]
    faces: np.ndarray
    vertex_count: int
    face_text: bytes
    first_vertices: np.ndarray
    notes: list[str]


def read_obj_sequence_first(files: list[Path]) -> ObjSequenceHeader:
    """Parse the first frame file fully (vertices, faces, notes)."""
    data = _read_bytes(files[0])
    mesh = parse_obj(data, path=files[0])
    if len(mesh.vertices) == 0:
        raise InvalidAnimationError(
            describe("OBJ frame has no vertices", expected="at least 1 'v' line", path=files[0])
        )
    return ObjSequenceHeader(
        files, mesh.faces, len(mesh.vertices), b"\n".join(_FACE_LINE.findall(data)), mesh.vertices, mesh.notes
    )


def iter_obj_sequence(header: ObjSequenceHeader) -> Iterator[np.ndarray]:
    """Yield float32 ``(n, 3)`` frames, one file at a time, checking each against the first."""
    yield header.first_vertices
    for path in header.files[1:]:
        data = _join_continuations(_read_bytes(path))
        vertices = _parse_vertex_lines(_VERTEX_LINE.findall(data), path)
        if len(vertices) != header.vertex_count:
            raise InvalidAnimationError(
                describe(
                    f"OBJ frame has a different vertex count from the first frame {str(header.files[0])!r}",
                    expected=header.vertex_count,
                    found=len(vertices),
                    path=path,
                )
            )
        face_lines = _FACE_LINE.findall(data)
        if b"\n".join(face_lines) != header.face_text:
            faces, _ = _parse_face_lines(data, face_lines, len(vertices), path)
            if faces.shape != header.faces.shape:
                raise InvalidAnimationError(
                    describe(
                        f"OBJ frame has a different face count from the first frame {str(header.files[0])!r}",
                        expected=f"{len(header.faces)} triangles",
                        found=f"{len(faces)} triangles",
                        path=path,
                    )
                )
            differ = np.flatnonzero((faces != header.faces).any(axis=1))
            if len(differ):
                first = int(differ[0])
                raise InvalidAnimationError(
                    describe(
                        f"OBJ frame has different faces from the first frame {str(header.files[0])!r}: "
                        f"{len(differ)} of {len(faces)} triangles differ, the first is triangle {first}",
                        expected=f"corners {(header.faces[first] + 1).tolist()} (1-based)",
                        found=f"{(faces[first] + 1).tolist()}",
                        path=path,
                    )
                )
        yield vertices


def format_obj(vertices: np.ndarray, face_text: bytes, *, comment: str = "") -> bytes:
    """OBJ bytes for one frame: ``v`` lines in order with ``%.9g``, then ``face_text``."""
    vertex_count = len(vertices)
    head = f"# {comment}\n" if comment else ""
    body = ("v %.9g %.9g %.9g\n" * vertex_count) % tuple(np.asarray(vertices, dtype=np.float32).ravel().tolist())
    return (head + body).encode("ascii") + face_text


def face_lines_text(faces: np.ndarray) -> bytes:
    """``f a b c`` lines (1-based) for int (f, 3) faces."""
    faces = np.asarray(faces, dtype=np.int64)
    return (("f %d %d %d\n" * len(faces)) % tuple((faces + 1).ravel().tolist())).encode("ascii")


def frame_file_name(index: int, frame_count: int | None) -> str:
    """``frame_0001.obj`` for frame 0: 1-based, at least 4 digits, as many as ``frame_count`` needs."""
    digits = max(4, len(str(frame_count))) if frame_count else 4
    return f"frame_{index + 1:0{digits}d}.obj"


def write_obj_sequence(
    directory: str | Path, frames: Iterable[np.ndarray], faces: np.ndarray, *, frame_count: int | None = None
) -> list[Path]:
    """Write one OBJ per frame (``frame_0001.obj`` ...) into a new or empty ``directory``.

    Frames are written into a temporary directory beside it which is renamed at the end, so
    ``directory`` never holds a partial sequence. Returns the written paths.
    """
    directory = Path(directory)
    face_text = face_lines_text(faces)
    names = []
    with atomic_directory(directory) as temp_dir:
        for index, frame in enumerate(frames):
            name = frame_file_name(index, frame_count)
            (temp_dir / name).write_bytes(format_obj(frame, face_text, comment=f"rtcodec frame {index + 1}"))
            names.append(name)
        if not names:
            raise InvalidAnimationError(describe("no frames to write", expected="at least 1"))
    return [directory / name for name in names]
