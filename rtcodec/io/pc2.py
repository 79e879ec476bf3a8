"""Point Cache 2 (``.pc2``): per-sample vertex positions, little-endian.

Layout (32-byte header, then samples)::

    offset  size  field
    0       12    signature  b"POINTCACHE2\\0"
    12      4     int32      file version, must be 1
    16      4     int32      point count
    20      4     float32    start frame
    24      4     float32    sample rate: scene frames per sample (Blender writes 1.0)
    28      4     int32      sample count
    32      ...   float32    x, y, z per point, per sample (sample-major)

The file stores no frames-per-second. This reader assumes a 30 fps scene, so the sample
rate in samples per second is ``30 / sample_rate`` (30 for Blender's files); an explicit
``fps`` given by the caller overrides it. The writer stores ``start_frame = 0`` and
``sample_rate = 30 / fps`` so the fps reads back (to float32 precision, rounded to 1e-6).

The header is checked against the file size before any sample is read; samples are then
read one at a time.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputFileError, InvalidAnimationError, describe
from ._files import atomic_write, file_size, iter_point_frames

__all__ = ["Pc2Header", "read_pc2_header", "iter_pc2_frames", "write_pc2", "SCENE_FPS"]

SIGNATURE = b"POINTCACHE2\0"
HEADER = struct.Struct("<12siiffi")
SCENE_FPS = 30.0


@dataclass(frozen=True)
class Pc2Header:
    point_count: int
    start_frame: float
    sample_rate: float
    sample_count: int

    @property
    def frame_size(self) -> int:
        return self.point_count * 12

    @property
    def fps(self) -> float:
        """Samples per second assuming a 30 fps scene: ``30 / sample_rate``, rounded to 1e-6."""
        return round(SCENE_FPS / self.sample_rate, 6)

    @property
    def start_time(self) -> float:
        """Seconds of the first sample on a 30 fps scene: ``start_frame / 30``."""
        return self.start_frame / SCENE_FPS


def read_pc2_header(path: str | Path) -> Pc2Header:
    """Read and check the header; the file size must be exactly header + samples."""
    path = Path(path)
    size = file_size(path)
    if size < HEADER.size:
        raise InputFileError(
            describe("PC2 header is truncated", expected=f"{HEADER.size} bytes", found=f"{size} bytes", path=path)
        )
    try:
        with open(path, "rb") as stream:
            raw = stream.read(HEADER.size)
    except OSError as error:
        raise InputFileError(describe(f"cannot read file ({error.strerror})", path=path)) from error
    signature, version, point_count, start_frame, sample_rate, sample_count = HEADER.unpack(raw)
    if signature != SIGNATURE:
        raise InputFileError(
            describe(
                "not a PC2 file",
                expected=repr(SIGNATURE),
                found=repr(signature),
                field="signature",
                offset=0,
                path=path,
            )
        )
    if version != 1:
        raise InputFileError(
            describe("unsupported PC2 version", expected=1, found=version, field="version", offset=12, path=path)
        )
    if point_count <= 0:
        raise InputFileError(
            describe("PC2 point count must be positive", found=point_count, field="point count", offset=16, path=path)
        )
    if not np.isfinite(sample_rate) or sample_rate <= 0:
        raise InputFileError(
            describe("PC2 sample rate must be positive", found=sample_rate, field="sample rate", offset=24, path=path)
        )
    if sample_count < 0:
        raise InputFileError(
            describe("PC2 sample count is negative", found=sample_count, field="sample count", offset=28, path=path)
        )
    expected = HEADER.size + sample_count * point_count * 12
    if size != expected:
        what = "PC2 file is truncated" if size < expected else "PC2 file has trailing bytes"
        raise InputFileError(
            describe(
                f"{what} ({sample_count} samples of {point_count} points)",
                expected=f"{expected} bytes",
                found=f"{size} bytes",
                path=path,
            )
        )
    if sample_count == 0:
        raise InvalidAnimationError(describe("PC2 file holds no samples", expected="at least 1", found=0, path=path))
    return Pc2Header(point_count, float(start_frame), float(sample_rate), sample_count)


def iter_pc2_frames(path: str | Path, header: Pc2Header) -> Iterator[np.ndarray]:
    """Yield float32 ``(point_count, 3)`` samples, reading one sample per step."""
    return iter_point_frames(
        Path(path),
        data_offset=HEADER.size,
        frame_count=header.sample_count,
        point_count=header.point_count,
        dtype="<f4",
        what="PC2 sample",
    )


def write_pc2(
    path: str | Path, frames: Iterable[np.ndarray], point_count: int, *, fps: float, start_time: float = 0.0
) -> int:
    """Write frames as PC2 atomically (sample count patched at the end); return the count.

    On a 30 fps scene: start frame ``30 x start_time``, sample rate ``30 / fps``."""
    sample_count = 0
    with atomic_write(Path(path)) as stream:
        stream.write(HEADER.pack(SIGNATURE, 1, point_count, start_time * SCENE_FPS, SCENE_FPS / fps, 0))
        for frame in frames:
            frame = np.asarray(frame, dtype=np.float32)
            if frame.shape != (point_count, 3):
                raise InvalidAnimationError(
                    describe(f"frame {sample_count} has the wrong shape", expected=(point_count, 3), found=frame.shape)
                )
            stream.write(frame.astype("<f4").tobytes())
            sample_count += 1
        if sample_count == 0:
            raise InvalidAnimationError(describe("no frames to write", expected="at least 1"))
        stream.seek(28)
        stream.write(struct.pack("<i", sample_count))
    return sample_count
