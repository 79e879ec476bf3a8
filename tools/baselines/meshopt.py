"""meshoptimizer's vertex codec on quantised frame deltas (optional: ``meshoptimizer``).

Every frame is quantised to the integer grid of spacing ``step`` (int32);
frame 0 is coded as it is and frame ``i > 0`` as ``q_i - q_{i-1}`` (the previous
*decoded* frame: the grid makes this lossless, so open and closed loop agree).
Each frame's ``(N, 3)`` int32 array goes through ``encode_vertex_buffer``; the
concatenated buffers (u32 length each) are zstd compressed. Error per
coordinate at most ``step / 2``.
"""

from __future__ import annotations

import struct

import numpy as np
import zstandard

from rtcodec.errors import (
    CorruptDataError,
    InvalidArgumentError,
    LimitExceededError,
    describe,
)

from ._pack import MAX_STREAM_VALUES, SectionReader, SectionWriter

__all__ = ["available", "decode", "encode"]

_MAGIC = b"RMOP"
_HEADER = struct.Struct("<IId")
_MAX_DECOMPRESSED = 1 << 31

try:
    import meshoptimizer as _meshopt
except ImportError:  # optional peer
    _meshopt = None


def available() -> bool:
    return _meshopt is not None


def _require() -> None:
    if _meshopt is None:
        raise ImportError("meshoptimizer is not installed (pip install rtcodec[peers])")


def encode(animation, *, step: float, level: int = 19) -> bytes:
    """Quantise at ``step``, delta against the previous frame, meshopt + zstd."""
    _require()
    frames = np.asarray(getattr(animation, "vertices", animation), dtype=np.float64)
    if not (np.isfinite(step) and step > 0):
        raise InvalidArgumentError(describe("meshopt grid step", expected="a positive number", found=step))
    integers = np.rint(frames / step)
    if np.abs(integers).max() >= 2**30:
        raise InvalidArgumentError(describe("meshopt grid step too fine for int32", found=step))
    integers = integers.astype(np.int32)
    deltas = np.concatenate([integers[:1], np.diff(integers, axis=0)], axis=0)
    parts = []
    for delta in deltas:
        buffer = _meshopt.encode_vertex_buffer(np.ascontiguousarray(delta), len(delta), 12)
        parts.append(struct.pack("<I", len(buffer)))
        parts.append(bytes(buffer))
    writer = SectionWriter(_MAGIC)
    writer.add(_HEADER.pack(frames.shape[0], frames.shape[1], step))
    writer.add(zstandard.ZstdCompressor(level=level).compress(b"".join(parts)))
    return writer.getvalue()


def decode(data: bytes) -> np.ndarray:
    _require()
    reader = SectionReader(data, _MAGIC, what="meshopt stream")
    header = reader.next("header")
    if len(header) != _HEADER.size:
        raise CorruptDataError(describe("meshopt header", expected=f"{_HEADER.size} bytes", found=len(header)))
    frame_count, vertex_count, step = _HEADER.unpack(header)
    if frame_count < 1 or vertex_count < 1 or frame_count * vertex_count * 3 > MAX_STREAM_VALUES:
        raise LimitExceededError(describe("meshopt sizes", found=f"M={frame_count} N={vertex_count}"))
    payload = reader.next("frames")
    reader.finish()
    try:
        declared = zstandard.frame_content_size(payload)
        if declared < 0 or declared > _MAX_DECOMPRESSED:
            raise LimitExceededError(
                describe("meshopt zstd content size", expected=f"known and <= {_MAX_DECOMPRESSED}", found=declared)
            )
        joined = zstandard.ZstdDecompressor().decompress(payload, max_output_size=declared)
    except zstandard.ZstdError as error:
        raise CorruptDataError(describe("meshopt zstd payload", found=str(error))) from error
    frames = np.empty((frame_count, vertex_count, 3), dtype=np.int64)
    offset = 0
    for index in range(frame_count):
        if offset + 4 > len(joined):
            raise CorruptDataError(describe("meshopt frame buffer", expected=f"frame {index}", found="end of data"))
        (size,) = struct.unpack_from("<I", joined, offset)
        buffer = joined[offset + 4 : offset + 4 + size]
        if len(buffer) != size:
            raise CorruptDataError(describe("meshopt frame buffer", expected=f"{size} bytes", found=len(buffer)))
        offset += 4 + size
        try:
            # dtype=None: meshoptimizer 0.2.30a0's dtype path allocates vertex_count
            # elements, not vertex_count * vertex_size bytes, and overruns it
            decoded = _meshopt.decode_vertex_buffer(vertex_count, 12, buffer)
        except (ValueError, RuntimeError) as error:
            raise CorruptDataError(describe("meshopt frame buffer", found=str(error))) from error
        frames[index] = np.ascontiguousarray(decoded).view(np.int32).reshape(vertex_count, 3)
    if offset != len(joined):
        raise CorruptDataError(describe("meshopt trailing bytes", expected=0, found=len(joined) - offset))
    return (np.cumsum(frames, axis=0) * step).astype(np.float32)
