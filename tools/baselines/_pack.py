"""Bytes helpers shared by the baseline codecs: integer streams and sections.

An *integer stream* is a flat array of signed integers stored as zigzag
unsigned values of the smallest byte width that holds them (1, 2, 4 or 8),
split into byte planes (all low bytes, then the next bytes...) and zstd
compressed::

    u8   width            1, 2, 4 or 8
    u64  count            number of integers
    ...  zstd frame       count * width bytes once decompressed

A *section file* is a 4-byte magic followed by sections, each a u32 length and
that many bytes; the reader refuses missing, short or trailing bytes.
All integers little-endian.
"""

from __future__ import annotations

import struct

import numpy as np
import zstandard

from rtcodec.errors import (
    CorruptDataError,
    LimitExceededError,
    RtbFormatError,
    TruncatedError,
    describe,
)
from rtcodec.format import intcode

__all__ = [
    "MAX_STREAM_VALUES",
    "SectionReader",
    "SectionWriter",
    "pack_ints",
    "predict_residuals",
    "quantise",
    "unpack_ints",
    "unpredict_residuals",
]

MAX_STREAM_VALUES = 1 << 28
_STREAM_HEADER = struct.Struct("<BQ")
_WIDTH_DTYPES = {1: np.uint8, 2: np.uint16, 4: np.uint32, 8: np.uint64}


def quantise(values: np.ndarray, step: float) -> np.ndarray:
    """``round(values / step)`` as int64 (round half to even, numpy's rule)."""
    return np.rint(np.asarray(values, dtype=np.float64) / step).astype(np.int64)


def pack_ints(values: np.ndarray, *, level: int = 19) -> bytes:
    """Encode a flat signed integer array as an integer stream (see module doc)."""
    flat = np.ascontiguousarray(np.asarray(values, dtype=np.int64).reshape(-1))
    zigzag = intcode.zigzag(flat)
    top = int(zigzag.max()) if zigzag.size else 0
    width = next(w for w in (1, 2, 4, 8) if top < (1 << (8 * w)))
    narrow = zigzag.astype(_WIDTH_DTYPES[width])
    planes = narrow.view(np.uint8).reshape(-1, width).T.copy()
    payload = zstandard.ZstdCompressor(level=level).compress(planes.tobytes())
    return _STREAM_HEADER.pack(width, flat.size) + payload


def unpack_ints(data: bytes, *, expected_count: int, what: str = "integer stream") -> np.ndarray:
    """Decode an integer stream holding exactly ``expected_count`` values, as int64."""
    if len(data) < _STREAM_HEADER.size:
        raise TruncatedError(
            describe(f"{what} header", expected=f"{_STREAM_HEADER.size} bytes", found=f"{len(data)} bytes")
        )
    width, count = _STREAM_HEADER.unpack_from(data)
    if width not in _WIDTH_DTYPES:
        raise CorruptDataError(describe(f"{what} byte width", expected="1, 2, 4 or 8", found=width))
    if count != expected_count:
        raise CorruptDataError(describe(f"{what} value count", expected=expected_count, found=count))
    if count > MAX_STREAM_VALUES:
        raise LimitExceededError(describe(f"{what} value count", expected=f"at most {MAX_STREAM_VALUES}", found=count))
    payload = data[_STREAM_HEADER.size :]
    size = count * width
    try:
        declared = zstandard.frame_content_size(payload)
    except zstandard.ZstdError as error:
        raise CorruptDataError(describe(f"{what} zstd frame header", found=str(error))) from error
    if declared not in (size, -1):
        raise CorruptDataError(describe(f"{what} zstd content size", expected=size, found=declared))
    try:
        raw = zstandard.ZstdDecompressor().decompress(payload, max_output_size=size)
    except zstandard.ZstdError as error:
        raise CorruptDataError(describe(f"{what} zstd payload", found=str(error))) from error
    if len(raw) != size:
        raise CorruptDataError(describe(f"{what} decompressed size", expected=size, found=len(raw)))
    planes = np.frombuffer(raw, dtype=np.uint8).reshape(width, count)
    return intcode.unzigzag(planes.T.copy().view(_WIDTH_DTYPES[width]).reshape(-1))


def predict_residuals(values: np.ndarray, order: int) -> np.ndarray:
    """Residuals of polynomial prediction of ``order`` (0, 1 or 2) along axis 0 (integers, lossless)."""
    residual = np.asarray(values, dtype=np.int64)
    for _ in range(order):
        residual = np.concatenate([residual[:1], np.diff(residual, axis=0)], axis=0)
    return residual


def unpredict_residuals(residual: np.ndarray, order: int) -> np.ndarray:
    """Inverse of :func:`predict_residuals`."""
    values = np.asarray(residual, dtype=np.int64)
    for _ in range(order):
        values = np.cumsum(values, axis=0)
    return values


class SectionWriter:
    """Collects length-prefixed sections after a magic; :meth:`getvalue` joins them."""

    def __init__(self, magic: bytes) -> None:
        self._parts = [magic]

    def add(self, section: bytes) -> None:
        self._parts.append(struct.pack("<I", len(section)))
        self._parts.append(bytes(section))

    def getvalue(self) -> bytes:
        return b"".join(self._parts)


class SectionReader:
    """Reads the sections written by :class:`SectionWriter`, checking every length."""

    def __init__(self, data: bytes, magic: bytes, *, what: str) -> None:
        self._data = memoryview(bytes(data))
        self._what = what
        if bytes(self._data[: len(magic)]) != magic:
            raise RtbFormatError(describe(f"{what} magic", expected=magic, found=bytes(self._data[: len(magic)])))
        self._offset = len(magic)

    def next(self, name: str) -> bytes:
        if self._offset + 4 > len(self._data):
            raise TruncatedError(
                describe(
                    f"{self._what} section {name!r} length",
                    expected="4 bytes",
                    found=f"{len(self._data) - self._offset} bytes",
                    offset=self._offset,
                )
            )
        (size,) = struct.unpack_from("<I", self._data, self._offset)
        start = self._offset + 4
        if start + size > len(self._data):
            raise TruncatedError(
                describe(
                    f"{self._what} section {name!r}",
                    expected=f"{size} bytes",
                    found=f"{len(self._data) - start} bytes",
                    offset=start,
                )
            )
        self._offset = start + size
        return bytes(self._data[start : self._offset])

    def finish(self) -> None:
        if self._offset != len(self._data):
            raise CorruptDataError(
                describe(
                    f"{self._what} trailing bytes",
                    expected=0,
                    found=len(self._data) - self._offset,
                    offset=self._offset,
                )
            )


class SpanningTree:
    """Breadth-first spanning forest of a mesh's vertex graph, for lossless prediction of vertex values.

    ``parent[v]`` is ``v``'s parent (``-1`` for each component's root, the
    component's lowest vertex index); ``levels`` lists vertices by depth. A value
    per vertex is predicted by its parent's: residual ``q[v] - q[parent[v]]``.
    Deterministic: the same faces always give the same tree, so a decoder that
    has the faces rebuilds it.
    """

    def __init__(self, faces: np.ndarray, vertex_count: int) -> None:
        import scipy.sparse as sp
        from scipy.sparse.csgraph import breadth_first_order

        faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        graph = sp.coo_matrix(
            (np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(vertex_count, vertex_count)
        ).tocsr()
        graph = graph + graph.T
        self.parent = np.full(vertex_count, -1, dtype=np.int64)
        depth = np.zeros(vertex_count, dtype=np.int64)
        seen = np.zeros(vertex_count, dtype=bool)
        for root in range(vertex_count):
            if seen[root]:
                continue
            order, predecessors = breadth_first_order(graph, root, directed=False, return_predecessors=True)
            seen[order] = True
            children = order[1:]
            self.parent[children] = predecessors[children]
            for vertex in children:  # order is breadth-first: a parent's depth is already set
                depth[vertex] = depth[self.parent[vertex]] + 1
        self.levels = [np.flatnonzero(depth == d) for d in range(1, int(depth.max()) + 1)] if vertex_count else []

    def residuals(self, values: np.ndarray, axis: int) -> np.ndarray:
        """``q[v] - q[parent[v]]`` along ``axis`` (the vertex axis); roots keep their value."""
        values = np.moveaxis(np.asarray(values, dtype=np.int64), axis, 0)
        residual = values.copy()
        child = self.parent >= 0
        residual[child] = values[child] - values[self.parent[child]]
        return np.moveaxis(residual, 0, axis)

    def values(self, residual: np.ndarray, axis: int) -> np.ndarray:
        """Inverse of :meth:`residuals`, one breadth-first level at a time."""
        values = np.moveaxis(np.asarray(residual, dtype=np.int64), axis, 0).copy()
        for level in self.levels:
            values[level] += values[self.parent[level]]
        return np.moveaxis(values, 0, axis)
