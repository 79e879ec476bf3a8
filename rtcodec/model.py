"""The animation model: a triangle mesh whose vertices move and whose faces stay.

:class:`Animation` holds everything in memory. :class:`FrameSource` is the
protocol for animations too large for memory: readers yield one ``(n, 3)``
frame at a time. An :class:`Animation` is itself a frame source.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .errors import InvalidAnimationError, describe

__all__ = ["Animation", "FrameSource", "start_time_of", "validate_faces", "validate_frame", "DEFAULT_FPS"]

DEFAULT_FPS = 30.0


@runtime_checkable
class FrameSource(Protocol):
    """Frames of one mesh with constant connectivity, read in order.

    ``frame_count`` is ``None`` when the source cannot tell before it is read
    to the end (a pipe, a generator). Iterating yields float32 arrays of shape
    ``(vertex_count, 3)``; a source may be iterable only once. A source may also have
    ``start_time``, the seconds of its first frame (:func:`start_time_of`; 0 when absent).
    """

    @property
    def faces(self) -> np.ndarray: ...

    @property
    def vertex_count(self) -> int: ...

    @property
    def frame_count(self) -> int | None: ...

    @property
    def fps(self) -> float: ...

    def __iter__(self) -> Iterator[np.ndarray]: ...


def start_time_of(source: Any) -> float:
    """A frame source's ``start_time`` (seconds of its first frame): optional, 0 when absent."""
    return float(getattr(source, "start_time", 0.0) or 0.0)


def validate_faces(faces: Any, vertex_count: int, *, where: str = "faces") -> np.ndarray:
    """Return ``faces`` as a C-contiguous int32 ``(f, 3)`` array, or raise.

    Zero faces is allowed (a point cloud). Every index must lie in
    ``[0, vertex_count)``. Degenerate and duplicate faces are kept as given.
    """
    array = np.asarray(faces)
    if array.size == 0:
        return np.zeros((0, 3), dtype=np.int32)
    if array.ndim != 2 or array.shape[1] != 3:
        raise InvalidAnimationError(describe(f"{where} has the wrong shape", expected="(f, 3)", found=array.shape))
    if not np.issubdtype(array.dtype, np.integer):
        if not np.issubdtype(array.dtype, np.floating) or not np.all(np.mod(array, 1) == 0):
            raise InvalidAnimationError(describe(f"{where} must hold integers", found=f"dtype {array.dtype}"))
    low, high = int(array.min()), int(array.max())
    if low < 0 or high >= vertex_count:
        bad = int(np.flatnonzero((array < 0) | (array >= vertex_count))[0])
        face_index, corner = divmod(bad, 3)
        raise InvalidAnimationError(
            describe(
                f"{where}: face {face_index} corner {corner} is out of range",
                expected=f"an index in [0, {vertex_count})",
                found=int(array.reshape(-1)[bad]),
            )
        )
    return np.ascontiguousarray(array, dtype=np.int32)


def validate_frame(frame: Any, vertex_count: int, *, frame_index: int) -> np.ndarray:
    """Return one frame as C-contiguous float32 ``(vertex_count, 3)``, or raise."""
    array = np.asarray(frame)
    if array.shape != (vertex_count, 3):
        raise InvalidAnimationError(
            describe(
                f"frame {frame_index} has the wrong shape",
                expected=(vertex_count, 3),
                found=array.shape,
            )
        )
    array = np.ascontiguousarray(array, dtype=np.float32)
    finite = np.isfinite(array)
    if not finite.all():
        vertex, axis = divmod(int(np.flatnonzero(~finite)[0]), 3)
        raise InvalidAnimationError(
            describe(
                f"frame {frame_index} vertex {vertex} coordinate {'xyz'[axis]} is not finite",
                expected="a finite float32",
                found=float(array[vertex, axis]),
            )
        )
    return array


@dataclass(frozen=True, eq=False)
class Animation:
    """A mesh animation with constant connectivity, validated on construction.

    Attributes:
        vertices: float32 ``(frame_count, vertex_count, 3)``, finite.
        faces: int32 ``(face_count, 3)``, indices in ``[0, vertex_count)``.
        fps: frames per second, > 0.
        metadata: free-form JSON-serialisable values (names, units, source).
        start_time: seconds of frame 0, finite; frame ``i`` is at ``start_time + i / fps``.
    """

    vertices: np.ndarray
    faces: np.ndarray
    fps: float = DEFAULT_FPS
    metadata: dict[str, Any] = field(default_factory=dict)
    start_time: float = 0.0

    def __post_init__(self) -> None:
        vertices = np.asarray(self.vertices)
        if vertices.ndim != 3 or vertices.shape[2] != 3:
            raise InvalidAnimationError(
                describe(
                    "vertices has the wrong shape",
                    expected="(frames, n, 3)",
                    found=vertices.shape,
                )
            )
        frame_count, vertex_count, _ = vertices.shape
        if frame_count < 1:
            raise InvalidAnimationError(describe("animation has no frames", expected="at least 1 frame", found=0))
        if vertex_count < 1:
            raise InvalidAnimationError(describe("animation has no vertices", expected="at least 1 vertex", found=0))
        vertices = np.ascontiguousarray(vertices, dtype=np.float32)
        finite = np.isfinite(vertices)
        if not finite.all():
            frame, rest = divmod(int(np.flatnonzero(~finite)[0]), vertex_count * 3)
            vertex, axis = divmod(rest, 3)
            raise InvalidAnimationError(
                describe(
                    f"frame {frame} vertex {vertex} coordinate {'xyz'[axis]} is not finite",
                    expected="a finite float32",
                    found=float(vertices[frame, vertex, axis]),
                )
            )
        faces = validate_faces(self.faces, vertex_count)
        fps = float(self.fps)
        if not np.isfinite(fps) or fps <= 0:
            raise InvalidAnimationError(describe("fps must be positive", found=self.fps))
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "faces", faces)
        start_time = float(self.start_time)
        if not np.isfinite(start_time):
            raise InvalidAnimationError(describe("start_time must be finite", found=self.start_time))
        object.__setattr__(self, "fps", fps)
        object.__setattr__(self, "start_time", start_time)
        object.__setattr__(self, "metadata", dict(self.metadata))

    @property
    def frame_count(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def vertex_count(self) -> int:
        return int(self.vertices.shape[1])

    def __iter__(self) -> Iterator[np.ndarray]:
        return iter(self.vertices)

    def __len__(self) -> int:
        return self.frame_count

    @classmethod
    def from_frames(cls, source: FrameSource, **metadata: Any) -> "Animation":
        """Read a whole frame source into memory."""
        frames = [validate_frame(f, source.vertex_count, frame_index=i) for i, f in enumerate(source)]
        if not frames:
            raise InvalidAnimationError(
                describe("frame source yielded no frames", expected="at least 1 frame", found=0)
            )
        return cls(np.stack(frames), source.faces, fps=source.fps, metadata=metadata, start_time=start_time_of(source))
