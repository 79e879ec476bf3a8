"""Integer arrays to bytes and back: zigzag, the narrowest width, frame deltas.

Packed form (spec/rtb-v1.md section 4.1)::

    u8 width (1, 2, 4 or 8)   then   count * width bytes, little-endian unsigned

Values are zigzag-mapped first (0, -1, 1, -2, ... -> 0, 1, 2, 3, ...), so small
signed residuals take one byte each and zstd sees long runs of zeros.
"""

from __future__ import annotations

import numpy as np

from ..errors import CorruptDataError, TruncatedError, describe

__all__ = [
    "zigzag",
    "unzigzag",
    "pack_uints",
    "unpack_uints",
    "packed_size",
    "pack_varints",
    "unpack_varints",
    "ByteCursor",
]

_WIDTH_DTYPES = {1: np.dtype("<u1"), 2: np.dtype("<u2"), 4: np.dtype("<u4"), 8: np.dtype("<u8")}


def zigzag(values: np.ndarray) -> np.ndarray:
    v = np.asarray(values, dtype=np.int64)
    return ((v << 1) ^ (v >> 63)).astype(np.uint64)


def unzigzag(values: np.ndarray) -> np.ndarray:
    u = np.asarray(values, dtype=np.uint64)
    return ((u >> np.uint64(1)).astype(np.int64)) ^ -((u & np.uint64(1)).astype(np.int64))


def pack_uints(values: np.ndarray) -> bytes:
    """``u8 width`` + values at the narrowest of 1/2/4/8 bytes."""
    u = np.asarray(values, dtype=np.uint64).ravel()
    top = int(u.max()) if u.size else 0
    width = 1 if top < 1 << 8 else 2 if top < 1 << 16 else 4 if top < 1 << 32 else 8
    return bytes([width]) + u.astype(_WIDTH_DTYPES[width]).tobytes()


def width_dtype(width: int, *, chunk: str, field: str, offset: int | None = None) -> np.dtype:
    """The little-endian unsigned dtype of a packed width byte; raise if it is not 1, 2, 4 or 8."""
    if width not in _WIDTH_DTYPES:
        raise CorruptDataError(
            describe("bad integer width", expected="1, 2, 4 or 8", found=width, chunk=chunk, field=field, offset=offset)
        )
    return _WIDTH_DTYPES[width]


def read_packed_uints(read_exact, count: int, *, chunk: str, field: str, offset: int | None = None) -> np.ndarray:
    """Packed values from a sequential reader: ``read_exact(n)`` returns the next n bytes."""
    dtype = width_dtype(read_exact(1)[0], chunk=chunk, field=field, offset=offset)
    return np.frombuffer(read_exact(count * dtype.itemsize), dtype=dtype).astype(np.uint64)


def packed_size(data: bytes | memoryview, offset: int, count: int, *, chunk: str, field: str) -> int:
    """Bytes that ``count`` packed values take at ``data[offset:]`` (header byte included); checks the width."""
    if offset >= len(data):
        raise TruncatedError(
            describe(
                "packed integers missing",
                expected="a width byte",
                found="end of payload",
                chunk=chunk,
                field=field,
                offset=offset,
            )
        )
    width = width_dtype(data[offset], chunk=chunk, field=field, offset=offset).itemsize
    size = 1 + count * width
    if offset + size > len(data):
        raise CorruptDataError(
            describe(
                "packed integers run past the payload",
                expected=f"{size} bytes",
                found=f"{len(data) - offset} bytes",
                chunk=chunk,
                field=field,
                offset=offset,
            )
        )
    return size


def unpack_uints(
    data: bytes | memoryview, offset: int, count: int, *, chunk: str, field: str
) -> tuple[np.ndarray, int]:
    """Inverse of :func:`pack_uints`; returns ``(uint64 values, bytes used)``."""
    size = packed_size(data, offset, count, chunk=chunk, field=field)
    width = data[offset]
    values = np.frombuffer(data, dtype=_WIDTH_DTYPES[width], count=count, offset=offset + 1).astype(np.uint64)
    return values, size


_VARINT_MAX_SIZE = 10  # 64 bits in 7-bit groups


def pack_varints(values: np.ndarray) -> bytes:
    """Unsigned LEB128 of zigzag(values): 7 bits per byte, high bit set on all but the last byte."""
    u = zigzag(np.asarray(values).ravel())
    sizes = np.ones(u.shape, dtype=np.int64)
    for shift in range(7, 64, 7):
        sizes += u >= (np.uint64(1) << np.uint64(shift))
    ends = np.cumsum(sizes)
    starts = ends - sizes
    out = np.zeros(int(ends[-1]) if u.size else 0, dtype=np.uint8)
    for b in range(_VARINT_MAX_SIZE):
        mask = sizes > b
        if not mask.any():
            break
        group = ((u[mask] >> np.uint64(7 * b)) & np.uint64(0x7F)).astype(np.uint8)
        more = (sizes[mask] > b + 1).astype(np.uint8) << 7
        out[starts[mask] + b] = group | more
    return out.tobytes()


def unpack_varints(
    data: bytes | memoryview, offset: int, count: int, *, chunk: str, field: str
) -> tuple[np.ndarray, int]:
    """Inverse of :func:`pack_varints`: ``(int64 values, bytes used)``; errors name chunk and field."""
    raw = np.frombuffer(data, dtype=np.uint8, offset=offset)
    if count == 0:
        return np.zeros(0, dtype=np.int64), 0
    head = raw[:count]
    if head.size == count and head.max() < 0x80:  # all one-byte varints: the common case for residuals
        return unzigzag(head.astype(np.uint64)), count
    ends = np.flatnonzero(raw < 0x80)[:count]
    if ends.size < count:
        raise CorruptDataError(
            describe(
                "varints run past the payload",
                expected=f"{count} values",
                found=f"{ends.size} values",
                chunk=chunk,
                field=field,
                offset=offset,
            )
        )
    starts = np.concatenate([[0], ends[:-1] + 1])
    sizes = ends - starts + 1
    if sizes.max() > _VARINT_MAX_SIZE:
        raise CorruptDataError(describe("varint longer than 10 bytes", chunk=chunk, field=field, offset=offset))
    u = np.zeros(count, dtype=np.uint64)
    for b in range(int(sizes.max())):
        mask = sizes > b
        group = (raw[starts[mask] + b] & 0x7F).astype(np.uint64)
        if b == _VARINT_MAX_SIZE - 1 and np.any(group > 1):
            raise CorruptDataError(describe("varint overflows 64 bits", chunk=chunk, field=field, offset=offset))
        u[mask] |= group << np.uint64(7 * b)
    return unzigzag(u), int(ends[-1]) + 1


class ByteCursor:
    """Sequential reads from a payload held in memory, with the interface of
    :class:`~rtcodec.format.framing.PayloadReader`: ``read_exact(n)``, ``read_varints(count)``,
    ``position``; running past the end raises :class:`CorruptDataError` naming ``chunk``."""

    def __init__(self, data: bytes | memoryview, chunk: str):
        self._data = memoryview(data)
        self._chunk = chunk
        self.position = 0

    @property
    def remaining(self) -> int:
        return len(self._data) - self.position

    def read_exact(self, size: int) -> bytes:
        if size > self.remaining:
            raise CorruptDataError(
                describe(
                    "read past the payload",
                    expected=f"{size} more bytes",
                    found=self.remaining,
                    chunk=self._chunk,
                    offset=self.position,
                )
            )
        out = bytes(self._data[self.position : self.position + size])
        self.position += size
        return out

    def read_varints(self, count: int, *, field: str) -> np.ndarray:
        window = self._data[self.position : self.position + count * _VARINT_MAX_SIZE]
        values, used = unpack_varints(window, 0, count, chunk=self._chunk, field=field)
        self.position += used
        return values
