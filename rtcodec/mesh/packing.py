"""Packed integer arrays (spec/base-mesh.md section 1).

*zpacked* (:func:`pack_zpacked`): ``u8 width`` then one zstd frame of ``count * width``
little-endian bytes. ``width`` is 0 (no values, nothing follows), 1, 2, 4 or 8; values are
unsigned (callers map signed values with :func:`rtcodec.format.intcode.zigzag` first). The frame
must declare its content size, and it must be ``count * width`` exactly: the decoder checks that
before decompressing.

*best* (:func:`pack_best`): ``u8 mode`` then, for mode 0, a zpacked array, for mode 1, a range-coded stream of
``small`` values whose model is chosen by the bit length of the previous value (clamped to
``RC_CONTEXTS - 1``). The encoder writes whichever is smaller.
"""

from __future__ import annotations

from array import array

import numpy as np
import zstandard

from rtcodec.errors import CorruptDataError, TruncatedError, describe
from rtcodec.mesh.rangecoder import RangeDecoder, RangeEncoder, small_uint_model


def int_array(values: np.ndarray, typecode: str = "q") -> array:
    """``values`` as an ``array`` of the same C type (``"q"`` int64, ``"I"`` uint32): 4-8 bytes an
    entry for the loops that read them item by item from Python (a list of Python ints takes about
    36, and leaves its int objects behind), indexed as fast."""
    return array(typecode, np.ascontiguousarray(values, dtype=np.dtype(typecode)).tobytes())


__all__ = ["pack_zpacked", "pack_best", "unpack_zpacked", "unpack_best", "int_array"]

_WIDTH_DTYPE = {1: "<u1", 2: "<u2", 4: "<u4", 8: "<u8"}


def pack_zpacked(values: np.ndarray) -> bytes:
    values = np.asarray(values, np.uint64).ravel()
    if values.size == 0:
        return b"\x00"
    top = int(values.max())
    width = 1 if top < 1 << 8 else 2 if top < 1 << 16 else 4 if top < 1 << 32 else 8
    raw = values.astype(_WIDTH_DTYPE[width]).tobytes()
    level = 19 if len(raw) < (1 << 20) else 9
    frame = zstandard.ZstdCompressor(level=level, write_content_size=True).compress(raw)
    return bytes((width,)) + frame


def unpack_zpacked(data: bytes, count: int, *, field: str, offset: int) -> np.ndarray:
    """Decode exactly ``count`` values (uint64) from all of ``data``."""
    if len(data) < 1:
        raise TruncatedError(
            describe("packed integers", expected=">= 1 byte", found="0 bytes", field=field, offset=offset)
        )
    width = data[0]
    if width == 0:
        if count != 0 or len(data) != 1:
            raise CorruptDataError(
                describe(
                    "packed integers of width 0",
                    expected=f"{count} values",
                    found=f"{len(data)} bytes",
                    field=field,
                    offset=offset,
                )
            )
        return np.zeros(0, np.uint64)
    if width not in _WIDTH_DTYPE:
        raise CorruptDataError(
            describe("packed integer width", expected="0, 1, 2, 4 or 8", found=width, field=field, offset=offset)
        )
    expected = count * width
    frame = data[1:]
    try:
        params = zstandard.get_frame_parameters(frame)
    except zstandard.ZstdError as exc:
        raise CorruptDataError(describe(f"zstd frame header ({exc})", field=field, offset=offset + 1)) from None
    if params.content_size != expected:
        raise CorruptDataError(
            describe(
                "zstd frame content size", expected=expected, found=params.content_size, field=field, offset=offset + 1
            )
        )
    try:
        stream = zstandard.ZstdDecompressor().decompressobj()
        raw = stream.decompress(frame)
    except zstandard.ZstdError as exc:
        raise CorruptDataError(describe(f"zstd frame ({exc})", field=field, offset=offset + 1)) from None
    if not stream.eof:
        raise TruncatedError(describe("zstd frame ended early", field=field, offset=offset + len(data)))
    if stream.unused_data:
        raise CorruptDataError(
            describe(
                "bytes after the zstd frame",
                found=f"{len(stream.unused_data)} bytes",
                field=field,
                offset=offset + len(data) - len(stream.unused_data),
            )
        )
    if len(raw) != expected:
        raise CorruptDataError(
            describe("zstd frame size", expected=expected, found=len(raw), field=field, offset=offset + 1)
        )
    return np.frombuffer(raw, dtype=_WIDTH_DTYPE[width]).astype(np.uint64)


RC_CONTEXTS = 20


def _rc_pack(values: np.ndarray) -> bytes:
    enc = RangeEncoder()
    models = [small_uint_model() for _ in range(RC_CONTEXTS)]
    ctx = 0
    for v in values.tolist():
        enc.encode_small_uint(models[ctx], v)
        k = v.bit_length()
        ctx = k if k < RC_CONTEXTS else RC_CONTEXTS - 1
    return enc.finish()


def pack_best(values: np.ndarray) -> bytes:
    """The smaller of mode 0 (zpacked) and mode 1 (range coded)."""
    values = np.asarray(values, np.uint64).ravel()
    zpacked = b"\x00" + pack_zpacked(values)
    if values.size == 0:
        return zpacked
    coded = b"\x01" + _rc_pack(values)
    return coded if len(coded) < len(zpacked) else zpacked


def unpack_best(data: bytes, count: int, *, field: str, offset: int) -> np.ndarray:
    """Decode exactly ``count`` values (uint64) from all of ``data`` (either mode)."""
    if len(data) < 1:
        raise TruncatedError(
            describe("integer array mode", expected=">= 1 byte", found="0 bytes", field=field, offset=offset)
        )
    if data[0] == 0:
        return unpack_zpacked(data[1:], count, field=field, offset=offset + 1)
    if data[0] != 1:
        raise CorruptDataError(
            describe("integer array mode", expected="0 or 1", found=data[0], field=field, offset=offset)
        )
    dec = RangeDecoder(data[1:], field=field, offset=offset + 1)
    models = [small_uint_model() for _ in range(RC_CONTEXTS)]
    out = [0] * count
    ctx = 0
    for i in range(count):
        v = dec.decode_small_uint(models[ctx])
        if v >> 64:
            raise CorruptDataError(describe("integer above 2**64 - 1", field=field, offset=offset + 1 + dec.pos))
        out[i] = v
        k = v.bit_length()
        ctx = k if k < RC_CONTEXTS else RC_CONTEXTS - 1
    if dec.consumed_size != len(data) - 1:
        raise CorruptDataError(describe("range-coded integers have unread bytes", field=field, offset=offset + 1))
    return np.asarray(out, dtype=np.uint64)
