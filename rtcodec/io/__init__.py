"""Animation files: read and write mesh animations with constant connectivity.

Formats, chosen by the path:

============================  =====  =====  ==========================================
path                          read   write  notes
============================  =====  =====  ==========================================
``*.npz``                     yes    yes    keys ``vertices``, ``faces``, optional ``fps``
directory, glob, ``*.obj``    yes    yes    one OBJ per frame, natural sort order
``*.pc2``                     yes    yes    Point Cache 2; faces from ``mesh=``
``*.mdd``                     yes    yes    MDD; faces from ``mesh=``
``*.gltf`` / ``*.glb``        yes    no     one clip baked at ``fps`` (default 30)
============================  =====  =====  ==========================================

:func:`open_frames` streams frame by frame where the format allows (OBJ sequences, PC2,
MDD, glTF bakes); ``.npz`` is read whole. :func:`read_animation` returns an in-memory
:class:`~rtcodec.model.Animation`. Every failure raises a
:class:`~rtcodec.errors.RtcodecError` naming the file.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import (
    InputFileError,
    InvalidAnimationError,
    InvalidArgumentError,
    UnsupportedInputError,
    describe,
)
from ..model import DEFAULT_FPS, Animation, FrameSource, start_time_of, validate_faces, validate_frame
from . import gltf, mdd, npz, obj, pc2
from ._files import atomic_write, give_default_mode
from .mesh_file import read_base_mesh

__all__ = [
    "open_frames",
    "read_animation",
    "write_animation",
    "list_clips",
    "StreamedFrames",
    "atomic_write",
    "give_default_mode",
    "READ_SUFFIXES",
    "WRITE_SUFFIXES",
]

READ_SUFFIXES = (".npz", ".obj", ".pc2", ".mdd", ".gltf", ".glb")
WRITE_SUFFIXES = (".npz", ".pc2", ".mdd")
_GLOB_CHARACTERS = set("*?[")


class StreamedFrames:
    """A re-iterable :class:`~rtcodec.model.FrameSource` over frames read on demand.

    Each iteration opens the file(s) again and yields validated float32 ``(n, 3)`` frames.
    ``metadata`` holds the source path, format and any notes (e.g. triangulated polygons);
    ``start_time`` the seconds of the first frame.
    """

    def __init__(
        self,
        *,
        faces: np.ndarray,
        vertex_count: int,
        frame_count: int | None,
        fps: float,
        frames: Callable[[], Iterator[np.ndarray]],
        metadata: dict[str, Any],
        start_time: float = 0.0,
    ) -> None:
        self._faces = validate_faces(faces, vertex_count)
        self._vertex_count = int(vertex_count)
        self._frame_count = frame_count
        fps = float(fps)
        if not np.isfinite(fps) or fps <= 0:
            raise InvalidAnimationError(describe("fps must be positive", found=fps, path=metadata.get("source")))
        self._fps = fps
        self.start_time = float(start_time)
        self._frames = frames
        self.metadata = metadata

    @property
    def faces(self) -> np.ndarray:
        return self._faces

    @property
    def vertex_count(self) -> int:
        return self._vertex_count

    @property
    def frame_count(self) -> int | None:
        return self._frame_count

    @property
    def fps(self) -> float:
        return self._fps

    def __iter__(self) -> Iterator[np.ndarray]:
        for index, frame in enumerate(self._frames()):
            yield validate_frame(frame, self._vertex_count, frame_index=index)

    def __repr__(self) -> str:
        return (
            f"StreamedFrames({self.metadata.get('source')!r}, vertices={self._vertex_count}, "
            f"frames={self._frame_count}, fps={self._fps})"
        )


def _kind(path: Path) -> str:
    """'obj-seq', or a suffix from READ_SUFFIXES; raises for unknown or missing input."""
    text = str(path)
    if path.is_dir():
        return "obj-seq"
    if not path.exists() and _GLOB_CHARACTERS & set(text):
        return "obj-seq"
    suffix = path.suffix.lower()
    if suffix not in READ_SUFFIXES:
        raise UnsupportedInputError(
            describe(
                "unknown animation file type",
                expected=" ".join(READ_SUFFIXES) + " or a directory of OBJ files",
                found=repr(suffix or "no extension"),
                path=path,
            )
        )
    if not path.exists():
        raise InputFileError(describe("file not found", path=path))
    return suffix


def _base_faces(mesh: Any, point_count: int, path: Path) -> tuple[np.ndarray, dict[str, Any]]:
    if mesh is None:
        raise InvalidArgumentError(
            describe(
                f"{path.suffix} files store no faces: give a base mesh (mesh=, rtenc --mesh: an "
                "OBJ/PLY/OFF/STL file, or an (f, 3) face array)",
                path=path,
            )
        )
    if isinstance(mesh, (str, Path)):
        vertices, faces = read_base_mesh(mesh)
        if len(vertices) != point_count:
            raise InvalidAnimationError(
                describe(
                    f"point count of {str(path)!r} differs from the vertex count of base mesh {str(mesh)!r}",
                    expected=f"{len(vertices)} (base mesh vertices)",
                    found=f"{point_count} (cache points)",
                )
            )
        return faces, {"base_mesh": str(mesh)}
    return validate_faces(mesh, point_count, where="mesh= faces"), {"base_mesh": "array"}


def _effective_fps(fps: float | None, stored: float | None) -> float:
    return float(fps) if fps is not None else (stored if stored is not None else DEFAULT_FPS)


def open_frames(
    path: str | Path, *, mesh: Any = None, clip: str | int | None = None, fps: float | None = None
) -> FrameSource:
    """Open an animation file as a frame source (streamed except for ``.npz``).

    Args:
        path: a file, a directory of OBJ frames, or a glob pattern of OBJ frames.
        mesh: for ``.pc2``/``.mdd``: base mesh file (OBJ/PLY/OFF/STL) or an (f, 3) face array.
        clip: for glTF: animation name or index (default: the first).
        fps: frames per second; overrides what the file stores (for glTF: the bake rate).

    ``fps`` defaults: ``.npz`` its ``fps`` key, PC2 ``30 / sample_rate``, MDD its uniform frame
    times, glTF and OBJ 30.
    """
    path = Path(path)
    kind = _kind(path)
    source = str(path)
    if kind == ".npz":
        return read_animation(path, fps=fps)
    if kind in ("obj-seq", ".obj"):
        files = [path] if kind == ".obj" else obj.find_obj_sequence(path)
        header = obj.read_obj_sequence_first(files)
        metadata = {
            "source": source,
            "format": "obj-sequence",
            "notes": list(header.notes),
            "files": [str(f) for f in files],
        }
        return StreamedFrames(
            faces=header.faces,
            vertex_count=header.vertex_count,
            frame_count=len(files),
            fps=_effective_fps(fps, None),
            frames=lambda: obj.iter_obj_sequence(header),
            metadata=metadata,
        )
    if kind == ".pc2":
        pc2_header = pc2.read_pc2_header(path)
        faces, extra = _base_faces(mesh, pc2_header.point_count, path)
        metadata = {
            "source": source,
            "format": "pc2",
            "pc2_start_frame": pc2_header.start_frame,
            "pc2_sample_rate": pc2_header.sample_rate,
            **extra,
        }
        return StreamedFrames(
            faces=faces,
            vertex_count=pc2_header.point_count,
            frame_count=pc2_header.sample_count,
            fps=_effective_fps(fps, pc2_header.fps),
            frames=lambda: pc2.iter_pc2_frames(path, pc2_header),
            metadata=metadata,
            start_time=pc2_header.start_time,
        )
    if kind == ".mdd":
        mdd_header = mdd.read_mdd_header(path)
        faces, extra = _base_faces(mesh, mdd_header.point_count, path)
        metadata = {"source": source, "format": "mdd", **extra}
        if mdd_header.uniform_fps is None and mdd_header.frame_count > 1:
            metadata["notes"] = ["MDD frame times are not uniform; fps not taken from them"]
        return StreamedFrames(
            faces=faces,
            vertex_count=mdd_header.point_count,
            frame_count=mdd_header.frame_count,
            fps=_effective_fps(fps, mdd_header.uniform_fps),
            frames=lambda: mdd.iter_mdd_frames(path, mdd_header),
            metadata=metadata,
            start_time=float(mdd_header.times[0]),
        )
    bake = gltf.bake_gltf(path, clip=clip, fps=fps)
    metadata = {
        "source": source,
        "format": "gltf",
        "clip": bake.clip_name,
        "clip_index": bake.clip_index,
        "start_time": float(bake.times[0]),
        "primitives": bake.primitives,
        "notes": list(bake.notes),
    }
    return StreamedFrames(
        faces=bake.faces,
        vertex_count=bake.vertex_count,
        frame_count=bake.frame_count,
        fps=bake.fps,
        frames=bake.__iter__,
        metadata=metadata,
        start_time=float(bake.times[0]),
    )


def read_animation(
    path: str | Path, *, mesh: Any = None, clip: str | int | None = None, fps: float | None = None
) -> Animation:
    """Read a whole animation into memory; arguments as for :func:`open_frames`."""
    path = Path(path)
    if _kind(path) == ".npz":
        stored = npz.read_npz(path)
        try:
            return Animation(
                stored.vertices,
                stored.faces,
                fps=_effective_fps(fps, stored.fps),
                metadata={"source": str(path), "format": "npz"},
                start_time=stored.start_time,
            )
        except InvalidAnimationError as error:
            raise InvalidAnimationError(f"{error} (file {str(path)!r})") from error
    source = open_frames(path, mesh=mesh, clip=clip, fps=fps)
    frames = list(source)
    if not frames:
        raise InvalidAnimationError(describe("animation has no frames", expected="at least 1", path=path))
    return Animation(
        np.stack(frames),
        source.faces,
        fps=source.fps,
        metadata=dict(getattr(source, "metadata", {})),
        start_time=start_time_of(source),
    )


def list_clips(path: str | Path) -> list[str]:
    """Animation names of a ``.gltf``/``.glb`` file (``animation_<i>`` for unnamed ones)."""
    path = Path(path)
    kind = _kind(path)
    if kind not in (".gltf", ".glb"):
        raise UnsupportedInputError(
            describe("only glTF files have clips", expected=".gltf or .glb", found=repr(kind), path=path)
        )
    return gltf.list_gltf_clips(path)


def _validated(source: FrameSource) -> Iterator[np.ndarray]:
    for index, frame in enumerate(source):
        yield validate_frame(frame, source.vertex_count, frame_index=index)


def write_animation(path: str | Path, animation: Animation | FrameSource) -> None:
    """Write an animation or frame source; the format follows ``path``.

    ``.npz``, ``.pc2``, ``.mdd`` (each keeps ``fps`` and ``start_time``); a path with no suffix (or an existing
    directory, or a path ending in a separator) is a new or empty directory for an OBJ sequence
    (``frame_0001.obj`` ...). Every writer goes through a temporary file or directory renamed at
    the end. PC2 and MDD store no faces: keep the base mesh (e.g. write it as OBJ) beside them.
    """
    text = str(path)
    path = Path(path)
    if not isinstance(animation, FrameSource):
        raise InvalidArgumentError(
            describe("write_animation needs an Animation or FrameSource", found=type(animation).__name__)
        )
    faces = validate_faces(animation.faces, animation.vertex_count)
    start_time = start_time_of(animation)
    suffix = path.suffix.lower()
    if path.is_dir() or text.endswith(("/", "\\")) or suffix == "":
        obj.write_obj_sequence(path, _validated(animation), faces, frame_count=animation.frame_count)
    elif suffix == ".npz":
        full = animation if isinstance(animation, Animation) else Animation.from_frames(animation)
        npz.write_npz(path, full.vertices, full.faces, full.fps, start_time=start_time)
    elif suffix == ".pc2":
        pc2.write_pc2(path, _validated(animation), animation.vertex_count, fps=animation.fps, start_time=start_time)
    elif suffix == ".mdd":
        mdd.write_mdd(
            path,
            _validated(animation),
            animation.vertex_count,
            fps=animation.fps,
            frame_count=animation.frame_count,
            start_time=start_time,
        )
    else:
        raise UnsupportedInputError(
            describe(
                "no writer for this file type",
                expected=" ".join(WRITE_SUFFIXES) + " or a directory for OBJ frames",
                found=repr(suffix),
                path=path,
            )
        )
