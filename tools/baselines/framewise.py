"""Frame-by-frame baselines with no model of motion: raw floats and quantised frames.

``raw``: every frame's float32 coordinates, zstd compressed (lossless).
``quantised``: every coordinate mapped to ``bits``-bit integers over the
animation's bounding box (per axis), stored as an integer stream
(:mod:`._pack`: minimal byte width, byte planes, zstd). Decoded value is the
centre of the integer's cell, so the error per coordinate is at most half a
cell: ``range / (2 (2^bits - 1))``.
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

from ._pack import (
    MAX_STREAM_VALUES,
    SectionReader,
    SectionWriter,
    pack_ints,
    unpack_ints,
)

__all__ = ["decode_quantised", "decode_raw", "encode_quantised", "encode_raw"]

_RAW_MAGIC = b"RRAW"
_QUANT_MAGIC = b"RQNT"
_SIZES = struct.Struct("<II")


def _frames(animation) -> np.ndarray:
    frames = np.asarray(getattr(animation, "vertices", animation))
    if frames.ndim != 3 or frames.shape[2] != 3 or frames.shape[0] < 1 or frames.shape[1] < 1:
        raise InvalidArgumentError(describe("animation shape", expected="(M, N, 3)", found=frames.shape))
    return frames


def _read_sizes(reader: SectionReader, what: str) -> tuple[int, int]:
    sizes = reader.next("sizes")
    if len(sizes) != _SIZES.size:
        raise CorruptDataError(describe(f"{what} sizes", expected=f"{_SIZES.size} bytes", found=len(sizes)))
    frame_count, vertex_count = _SIZES.unpack(sizes)
    if frame_count < 1 or vertex_count < 1 or frame_count * vertex_count * 3 > MAX_STREAM_VALUES:
        raise LimitExceededError(
            describe(
                f"{what} sizes",
                expected=f"1 <= M*N*3 <= {MAX_STREAM_VALUES}",
                found=f"M={frame_count} N={vertex_count}",
            )
        )
    return frame_count, vertex_count


def encode_raw(animation, *, level: int = 19) -> bytes:
    """float32 frames, zstd at ``level``."""
    frames = np.ascontiguousarray(_frames(animation), dtype="<f4")
    writer = SectionWriter(_RAW_MAGIC)
    writer.add(_SIZES.pack(frames.shape[0], frames.shape[1]))
    writer.add(zstandard.ZstdCompressor(level=level).compress(frames.tobytes()))
    return writer.getvalue()


def decode_raw(data: bytes) -> np.ndarray:
    reader = SectionReader(data, _RAW_MAGIC, what="raw stream")
    frame_count, vertex_count = _read_sizes(reader, "raw stream")
    payload = reader.next("frames")
    reader.finish()
    size = frame_count * vertex_count * 12
    try:
        declared = zstandard.frame_content_size(payload)
        if declared not in (size, -1):
            raise CorruptDataError(describe("raw zstd content size", expected=size, found=declared))
        raw = zstandard.ZstdDecompressor().decompress(payload, max_output_size=size)
    except zstandard.ZstdError as error:
        raise CorruptDataError(describe("raw zstd payload", found=str(error))) from error
    if len(raw) != size:
        raise CorruptDataError(describe("raw decompressed size", expected=size, found=len(raw)))
    return np.frombuffer(raw, dtype="<f4").reshape(frame_count, vertex_count, 3).astype(np.float32)


def encode_quantised(animation, *, bits: int = 16, level: int = 19) -> bytes:
    """Each coordinate as a ``bits``-bit integer over the animation's per-axis range."""
    if not 1 <= bits <= 31:
        raise InvalidArgumentError(describe("quantisation bits", expected="1..31", found=bits))
    frames = _frames(animation).astype(np.float64)
    low = frames.reshape(-1, 3).min(axis=0)
    span = np.maximum(frames.reshape(-1, 3).max(axis=0) - low, 1e-30)
    levels = (1 << bits) - 1
    integers = np.rint((frames - low) / span * levels).astype(np.int64) - (1 << (bits - 1))
    writer = SectionWriter(_QUANT_MAGIC)
    writer.add(_SIZES.pack(frames.shape[0], frames.shape[1]))
    writer.add(struct.pack("<B3d3d", bits, *low, *span))
    writer.add(pack_ints(integers, level=level))
    return writer.getvalue()


def decode_quantised(data: bytes) -> np.ndarray:
    reader = SectionReader(data, _QUANT_MAGIC, what="quantised stream")
    frame_count, vertex_count = _read_sizes(reader, "quantised stream")
    grid = reader.next("grid")
    if len(grid) != 49:
        raise CorruptDataError(describe("quantised grid", expected="49 bytes", found=len(grid)))
    bits, *numbers = struct.unpack("<B3d3d", grid)
    if not 1 <= bits <= 31:
        raise CorruptDataError(describe("quantisation bits", expected="1..31", found=bits))
    low, span = np.array(numbers[:3]), np.array(numbers[3:])
    integers = unpack_ints(
        reader.next("frames"), expected_count=frame_count * vertex_count * 3, what="quantised frames"
    )
    reader.finish()
    levels = (1 << bits) - 1
    values = (integers.reshape(frame_count, vertex_count, 3) + (1 << (bits - 1))) / levels * span + low
    return values.astype(np.float32)
