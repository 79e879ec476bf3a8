"""MDD point cache (``.mdd``): per-frame vertex positions, big-endian.

Layout::

    offset      size            field
    0           4               int32    frame count F
    4           4               int32    point count P
    8           4 * F           float32  time of each frame, seconds
    8 + 4F      12 * P * F      float32  x, y, z per point, per frame (frame-major)

fps is ``(F - 1) / (t[F-1] - t[0])`` when the times are uniform (within 1e-4 relative;
rounded to 1e-3 when that is within 1e-5 relative); otherwise, or with one frame, the caller's
fps or 30. The writer stores ``t[i] = i / fps``.

The header is checked against the file size before the times or any frame is read; frames
are then read one at a time.
"""

from __future__ import annotations

import shutil
import struct
import tempfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputFileError, InvalidAnimationError, describe
from ._files import atomic_write, file_size, iter_point_frames

__all__ = ["MddHeader", "read_mdd_header", "iter_mdd_frames", "write_mdd"]

COUNTS = struct.Struct(">ii")


@dataclass(frozen=True)
class MddHeader:
    frame_count: int
    point_count: int
    times: np.ndarray  # float64 seconds
    uniform_fps: float | None  # None when the times are not uniform or there is one frame

    @property
    def data_offset(self) -> int:
        return COUNTS.size + 4 * self.frame_count

    @property
    def frame_size(self) -> int:
        return self.point_count * 12


def _uniform_fps(times: np.ndarray) -> float | None:
    if len(times) < 2:
        return None
    steps = np.diff(times)
    span = times[-1] - times[0]
    step = span / (len(times) - 1)
    if span <= 0 or not np.all(np.abs(steps - step) <= 1e-4 * step):
        return None
    fps = (len(times) - 1) / span
    rounded = round(fps, 3)
    return rounded if abs(rounded - fps) <= 1e-5 * fps else fps


def read_mdd_header(path: str | Path) -> MddHeader:
    """Read and check counts and times; the file size must be exactly what they declare."""
    path = Path(path)
    size = file_size(path)
    if size < COUNTS.size:
        raise InputFileError(
            describe("MDD header is truncated", expected=f"{COUNTS.size} bytes", found=f"{size} bytes", path=path)
        )
    try:
        with open(path, "rb") as stream:
            frame_count, point_count = COUNTS.unpack(stream.read(COUNTS.size))
            if frame_count < 0 or point_count <= 0:
                raise InputFileError(
                    describe(
                        "MDD counts out of range",
                        expected="frame count >= 0, point count > 0",
                        found=f"frame count {frame_count}, point count {point_count}",
                        path=path,
                    )
                )
            expected = COUNTS.size + 4 * frame_count + 12 * point_count * frame_count
            if size != expected:
                what = "MDD file is truncated" if size < expected else "MDD file has trailing bytes"
                raise InputFileError(
                    describe(
                        f"{what} ({frame_count} frames of {point_count} points)",
                        expected=f"{expected} bytes",
                        found=f"{size} bytes",
                        path=path,
                    )
                )
            if frame_count == 0:
                raise InvalidAnimationError(
                    describe("MDD file holds no frames", expected="at least 1", found=0, path=path)
                )
            times = np.frombuffer(stream.read(4 * frame_count), dtype=">f4").astype(np.float64)
    except OSError as error:
        if isinstance(error, InputFileError):
            raise
        raise InputFileError(describe(f"cannot read file ({error.strerror})", path=path)) from error
    if not np.all(np.isfinite(times)):
        raise InputFileError(describe("MDD frame times are not finite", path=path, offset=8))
    return MddHeader(frame_count, point_count, times, _uniform_fps(times))


def iter_mdd_frames(path: str | Path, header: MddHeader) -> Iterator[np.ndarray]:
    """Yield float32 ``(point_count, 3)`` frames, reading one frame per step."""
    return iter_point_frames(
        Path(path),
        data_offset=header.data_offset,
        frame_count=header.frame_count,
        point_count=header.point_count,
        dtype=">f4",
        what="MDD frame",
    )


def write_mdd(
    path: str | Path,
    frames: Iterable[np.ndarray],
    point_count: int,
    *,
    fps: float,
    frame_count: int | None = None,
    start_time: float = 0.0,
) -> int:
    """Write frames as MDD atomically, frame ``i`` at ``start_time + i / fps``; return the frame count.

    With ``frame_count`` unknown the frames are spooled to a temporary file first, since the
    times precede the frames.
    """

    def encoded() -> Iterator[bytes]:
        for index, frame in enumerate(frames):
            frame = np.asarray(frame, dtype=np.float32)
            if frame.shape != (point_count, 3):
                raise InvalidAnimationError(
                    describe(f"frame {index} has the wrong shape", expected=(point_count, 3), found=frame.shape)
                )
            yield frame.astype(">f4").tobytes()

    def header(count: int) -> bytes:
        if count == 0:
            raise InvalidAnimationError(describe("no frames to write", expected="at least 1"))
        times = start_time + np.arange(count, dtype=np.float64) / fps
        return COUNTS.pack(count, point_count) + times.astype(">f4").tobytes()

    path = Path(path)
    with atomic_write(path) as stream:
        if frame_count is not None:
            stream.write(header(frame_count))
            written = 0
            for raw in encoded():
                if written == frame_count:
                    raise InvalidAnimationError(describe("frame source yielded too many frames", expected=frame_count))
                stream.write(raw)
                written += 1
            if written != frame_count:
                raise InvalidAnimationError(
                    describe("frame source yielded too few frames", expected=frame_count, found=written)
                )
        else:
            with tempfile.TemporaryFile(dir=path.parent if str(path.parent) else None) as spool:
                written = 0
                for raw in encoded():
                    spool.write(raw)
                    written += 1
                stream.write(header(written))
                spool.seek(0)
                shutil.copyfileobj(spool, stream)
    return written
