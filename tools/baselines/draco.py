"""Draco per frame (optional: ``DracoPy``), with the cost of restoring vertex order.

Every frame is a Draco mesh (positions + the constant faces) at
``quantization_bits`` and ``compression_level``. Draco's Edgebreaker reorders
vertices (and merges ones that coincide after quantisation), so the decoder
needs a map from each original vertex to a decoded vertex. The encoder finds
it by nearest neighbour (it holds the originals) and stores it packed at
``ceil(log2 n_decoded)`` bits per vertex, once, since the traversal depends on
the connectivity only. A frame keeps the previous map (flag 0) while that map
puts every vertex within Draco's own bound (half a quantisation cell's
diagonal); otherwise (Draco merged coincident vertices, so the numbering
shifted) it stores a new map, either in full (flag 1) or as an integer stream
of differences from the previous map (flag 2), whichever is smaller.
``preserve_order=True`` (DracoPy's option) is the alternative; it costs far
more (measured about 4x on the chicken at 12 bits), so it is not the default.

Layout: magic ``RDRC``, header ``<II`` (M, N), then per frame a section holding
flag byte (0 keep map, 1 new map follows: ``<I`` n_decoded + packed bits), then
a section with that frame's Draco buffer.
"""

from __future__ import annotations

import struct

import numpy as np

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

__all__ = ["available", "decode", "encode", "pack_indices", "unpack_indices"]

_MAGIC = b"RDRC"
_SIZES = struct.Struct("<II")

try:
    import DracoPy as _draco
except ImportError:  # optional peer
    _draco = None


def available() -> bool:
    return _draco is not None


def _require() -> None:
    if _draco is None:
        raise ImportError("DracoPy is not installed (pip install rtcodec[peers])")


def _index_bits(limit: int) -> int:
    return max(1, int(np.ceil(np.log2(limit)))) if limit > 1 else 1


def pack_indices(indices: np.ndarray, limit: int) -> bytes:
    """Indices in ``[0, limit)`` at ``ceil(log2 limit)`` bits each, MSB first."""
    bits = _index_bits(limit)
    values = np.asarray(indices, dtype=np.uint64)
    shifts = np.arange(bits - 1, -1, -1, dtype=np.uint64)
    planes = ((values[:, None] >> shifts) & np.uint64(1)).astype(np.uint8)
    return np.packbits(planes.reshape(-1)).tobytes()


def unpack_indices(data: bytes, count: int, limit: int) -> np.ndarray:
    bits = _index_bits(limit)
    if len(data) != (count * bits + 7) // 8:
        raise CorruptDataError(
            describe("Draco vertex map", expected=f"{(count * bits + 7) // 8} bytes", found=len(data))
        )
    planes = np.unpackbits(np.frombuffer(data, dtype=np.uint8))[: count * bits].reshape(count, bits)
    weights = (1 << np.arange(bits - 1, -1, -1)).astype(np.int64)
    values = planes.astype(np.int64) @ weights
    if values.size and values.max() >= limit:
        raise CorruptDataError(describe("Draco vertex map index", expected=f"< {limit}", found=int(values.max())))
    return values


def encode(animation, faces: np.ndarray, *, quantization_bits: int = 12, compression_level: int = 7) -> bytes:
    """Draco per frame plus the vertex map (see module doc)."""
    _require()
    from scipy.spatial import cKDTree

    frames = np.asarray(getattr(animation, "vertices", animation), dtype=np.float32)
    if not 1 <= quantization_bits <= 30:
        raise InvalidArgumentError(describe("Draco quantization bits", expected="1..30", found=quantization_bits))
    faces = np.asarray(faces, dtype=np.uint32)
    writer = SectionWriter(_MAGIC)
    writer.add(_SIZES.pack(frames.shape[0], frames.shape[1]))
    previous = None
    for frame in frames:
        buffer = _draco.encode(frame, faces, quantization_bits=quantization_bits, compression_level=compression_level)
        points = np.asarray(_draco.decode(buffer).points, dtype=np.float64).reshape(-1, 3)
        original = frame.astype(np.float64)
        cell = float(np.ptp(original, axis=0).max()) / ((1 << quantization_bits) - 1)
        bound = 0.5 * np.sqrt(3.0) * cell * 1.001 + 1e-7
        if (
            previous is not None
            and len(points) == previous[0]
            and np.sqrt(np.sum((points[previous[1]] - original) ** 2, axis=1)).max() <= bound
        ):
            writer.add(b"\x00")
            writer.add(buffer)
            continue
        _, mapping = cKDTree(points).query(original)
        full = b"\x01" + struct.pack("<I", len(points)) + pack_indices(mapping, len(points))
        if previous is not None:
            delta = b"\x02" + struct.pack("<I", len(points)) + pack_ints(mapping - previous[1])
            full = min(full, delta, key=len)
        writer.add(full)
        previous = (len(points), mapping)
        writer.add(buffer)
    return writer.getvalue()


def decode(data: bytes) -> np.ndarray:
    _require()
    reader = SectionReader(data, _MAGIC, what="Draco stream")
    sizes = reader.next("sizes")
    if len(sizes) != _SIZES.size:
        raise CorruptDataError(describe("Draco sizes", expected=f"{_SIZES.size} bytes", found=len(sizes)))
    frame_count, vertex_count = _SIZES.unpack(sizes)
    if frame_count < 1 or vertex_count < 1 or frame_count * vertex_count * 3 > MAX_STREAM_VALUES:
        raise LimitExceededError(describe("Draco sizes", found=f"M={frame_count} N={vertex_count}"))
    frames = np.empty((frame_count, vertex_count, 3), dtype=np.float32)
    mapping = None
    decoded_count = 0
    for index in range(frame_count):
        flag = reader.next(f"frame {index} map")
        if flag[:1] == b"\x01" and len(flag) >= 5:
            (decoded_count,) = struct.unpack_from("<I", flag, 1)
            mapping = unpack_indices(flag[5:], vertex_count, decoded_count)
        elif flag[:1] == b"\x02" and len(flag) >= 5 and mapping is not None:
            (decoded_count,) = struct.unpack_from("<I", flag, 1)
            mapping = mapping + unpack_ints(flag[5:], expected_count=vertex_count, what="Draco map delta")
            if mapping.min() < 0 or mapping.max() >= decoded_count:
                raise CorruptDataError(
                    describe(
                        f"Draco frame {index} map", expected=f"indices < {decoded_count}", found=int(mapping.max())
                    )
                )
        elif flag != b"\x00" or mapping is None:
            raise CorruptDataError(
                describe(f"Draco frame {index} map flag", expected="0 after a map, or 1", found=flag[:1])
            )
        try:
            points = np.asarray(_draco.decode(reader.next(f"frame {index}")).points, dtype=np.float32).reshape(-1, 3)
        except Exception as error:  # DracoPy raises its own types; re-raise as ours
            raise CorruptDataError(
                describe(f"Draco frame {index}", found=f"{type(error).__name__}: {error}")
            ) from error
        if len(points) != decoded_count:
            raise CorruptDataError(
                describe(f"Draco frame {index} vertex count", expected=decoded_count, found=len(points))
            )
        frames[index] = points[mapping]
    reader.finish()
    return frames
